"""Shared test helpers: parsing a family docstring's tables."""

import re

import mtbench


def task(env, task_type: str, **params) -> mtbench.Task:
    """A hand-made task of ``env``'s distribution (split 'sampled')."""
    return mtbench.Task(task_type, params, 0, "sampled", env.unwrapped.task_distribution.name)


def _indices(cell: str) -> list[int] | None:
    """The indices a table cell lists: '3', '0, 1' or '29-112'; None for a non-index cell."""
    out = []
    for part in cell.split(","):
        part = part.strip()
        if re.fullmatch(r"\d+", part):
            out.append(int(part))
        elif re.fullmatch(r"\d+-\d+", part):
            lo, hi = map(int, part.split("-"))
            out += list(range(lo, hi + 1))
        else:
            return None
    return out


def observation_tables(doc: str) -> dict[int, int]:
    """For each '## Observation (N)' section of a docstring: N -> the number of indices its table lists."""
    sections = re.findall(r"^## Observation \((\d+)\)[^\n]*\n(.*?)(?=^## )", doc, flags=re.M | re.S)
    assert sections, "the docstring has no '## Observation (N)' section"
    tables = {}
    for declared, body in sections:
        indices = []
        for line in body.splitlines():
            if not line.strip().startswith("|"):
                continue
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            found = _indices(cells[0])
            if found is not None:
                indices += found
        assert indices == list(range(len(indices))), f"observation table indices are not 0..n-1: {indices}"
        tables[int(declared)] = len(indices)
    return tables
