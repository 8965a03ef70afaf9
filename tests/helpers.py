"""Shared test helpers: parsing a family docstring's tables."""

import re


def observation_table_size(doc: str) -> tuple[int, int]:
    """(the N of the '## Observation (N)' heading, the number of indices its table rows list)."""
    match = re.search(r"^## Observation \((\d+)\)\n(.*?)(?=^## )", doc, flags=re.M | re.S)
    assert match, "the docstring has no '## Observation (N)' section"
    declared, body = int(match.group(1)), match.group(2)
    indices = []
    for line in body.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and re.fullmatch(r"\d+(, \d+)*", cells[0]):
            indices += [int(i) for i in cells[0].split(",")]
    assert indices == list(range(len(indices))), f"observation table indices are not 0..n-1: {indices}"
    return declared, len(indices)
