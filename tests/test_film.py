"""mtbench.film: videos (MP4 through imageio-ffmpeg, GIF without it) and filmstrips of frames."""

import numpy as np
import pytest
from matplotlib.image import imread
from PIL import Image

from mtbench import film


def frames(n=7, height=32, width=48):
    return [np.full((height, width, 3), 30 * i, np.uint8) for i in range(n)]


def test_an_mp4_holds_every_frame_at_its_size_and_rate(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    assert film.video_format() == "mp4"
    path = film.write_video(frames(), tmp_path / "clip", fps=5)
    assert path == tmp_path / "clip.mp4"
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert meta["size"] == (48, 32) and meta["fps"] == 5 and meta["codec"] == "h264"
    assert sum(1 for _ in reader) == 7
    with pytest.raises(ValueError, match=r"an MP4 \(yuv420p\) needs an even width and height, got 47×32"):
        film.write_video(frames(width=47), tmp_path / "odd", fps=5)


def test_without_ffmpeg_the_video_is_a_gif(tmp_path, monkeypatch):
    monkeypatch.setattr(film, "video_format", lambda: "gif")
    path = film.write_video(frames(width=47), tmp_path / "clip", fps=5)
    assert path == tmp_path / "clip.gif"
    with Image.open(path) as gif:
        assert gif.size == (47, 32) and gif.n_frames == 7 and gif.info["duration"] == 200


def test_bad_frames_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no frames"):
        film.write_video([], tmp_path / "x", fps=5)
    with pytest.raises(ValueError, match="of one shape"):
        film.write_video(frames(2) + frames(1, height=16), tmp_path / "x", fps=5)
    with pytest.raises(ValueError, match="fps must be positive"):
        film.write_video(frames(), tmp_path / "x", fps=0)


def test_a_filmstrip_is_a_deterministic_png(tmp_path):
    a = film.filmstrip(frames(3), ["step 0", "step 5", "step 10"], tmp_path / "a.png", "a title")
    b = film.filmstrip(frames(3), ["step 0", "step 5", "step 10"], tmp_path / "b.png", "a title")
    assert a.read_bytes() == b.read_bytes()
    image = imread(a)
    assert image.shape[1] > image.shape[0] > 0, "side by side"
    with pytest.raises(ValueError, match="3 frames need as many labels, got 2"):
        film.filmstrip(frames(3), ["step 0", "step 5"], tmp_path / "c.png", "a title")
