"""Videos and filmstrips of rendered frames, as ``mtbench render`` writes them (numpy and matplotlib; no agent).

- :func:`write_video`: an MP4 (H.264, yuv420p, which every player reads) through the ffmpeg that
  imageio-ffmpeg bundles (the ``render`` extra); without it, a GIF through Pillow (a matplotlib
  dependency, so always there). The returned path's suffix says which.
- :func:`filmstrip`: a few frames side by side, each titled with its label (the step), in one PNG
  written without version metadata, as the report's figures are.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

PNG_METADATA = {"Software": None}  # no version strings: the same frames give the same bytes


def video_format() -> str:
    """``"mp4"`` where imageio-ffmpeg and its ffmpeg binary are installed, else ``"gif"``."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return "gif"
    return "mp4"


def _check_frames(frames: Sequence[np.ndarray]) -> tuple[int, int]:
    if len(frames) == 0:
        raise ValueError("no frames to write")
    shapes = {f.shape for f in frames}
    if len(shapes) > 1 or len(frames[0].shape) != 3 or frames[0].shape[2] != 3 or frames[0].dtype != np.uint8:
        raise ValueError(f"frames must be (height, width, 3) uint8 arrays of one shape, got shapes {sorted(shapes)} "
                         f"of {frames[0].dtype}")
    height, width, _ = frames[0].shape
    return height, width


def write_video(frames: Sequence[np.ndarray], stem: str | Path, fps: float) -> Path:
    """``frames`` as ``stem``.mp4 (or ``stem``.gif without ffmpeg: :func:`video_format`) at ``fps``; the path."""
    height, width = _check_frames(frames)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    stem = Path(stem)
    if video_format() == "gif":
        from PIL import Image

        path = stem.with_suffix(".gif")
        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
        return path
    import imageio_ffmpeg

    if width % 2 or height % 2:
        raise ValueError(f"an MP4 (yuv420p) needs an even width and height, got {width}×{height}")
    path = stem.with_suffix(".mp4")
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                         pix_fmt_out="yuv420p", macro_block_size=1, ffmpeg_log_level="error")
    writer.send(None)  # start the ffmpeg process
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
    writer.close()
    return path


def filmstrip(frames: Sequence[np.ndarray], labels: Sequence[str], path: str | Path, title: str) -> Path:
    """``frames`` side by side, each above its label, under ``title``, as a PNG at ``path``."""
    height, width = _check_frames(frames)
    if len(labels) != len(frames):
        raise ValueError(f"{len(frames)} frames need as many labels, got {len(labels)}")
    inches = 2.2  # per frame
    fig = Figure(figsize=(inches * len(frames), inches * height / width + 0.7))
    axes = fig.subplots(1, len(frames), squeeze=False)[0]
    for ax, frame, label in zip(axes, frames, labels):
        ax.imshow(frame)
        ax.set_title(label, fontsize=9)
        ax.set_axis_off()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, metadata=PNG_METADATA)
    return path
