"""``.mp4`` frames through imageio-ffmpeg (storage.video.write_frames), read back with the
same library: every frame, the display size (padded to even, never rescaled) and the
content (frames of known brightness in a known order)."""

import imageio_ffmpeg
import numpy as np
import pytest

from fluxprobe.storage.video import Look, write_frames


def _read(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]
    return (w, h), frames


@pytest.mark.parametrize(("ny", "nx", "scale"), [(6, 8, 8), (3, 5, 7), (9, 4, 1)])
def test_mp4_frame_count_size_and_order(tmp_path, ny, nx, scale):
    n = 12
    # frame k is uniformly k/(n-1) of the brightest frame: display luminance rises with k
    frames = np.ones((n, ny, nx)) * (np.arange(n) / (n - 1))[:, None, None] * 1e6
    out = write_frames(
        tmp_path / "v.mp4", frames, times_s=np.arange(n) * 1e-3, fps_display=25,
        look=Look(scale=scale, stamp=False, cmap="gray", gamma=1.0),
    )  # fmt: skip
    count, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert count == n
    assert secs == pytest.approx(n / 25, abs=1.5 / 25)
    (w, h), got = _read(out)
    W, H = nx * scale, ny * scale
    assert (w, h) == (W + W % 2, H + H % 2)
    assert len(got) == n
    mean = np.array([g[:H, :W].mean() for g in got])
    # a grey ramp from 0 to 255 in 12 steps (23.2 grey levels apart); H.264 at the default
    # quality and the yuv420p round trip keep a flat grey within ~6 levels (a 4 x 9 frame)
    np.testing.assert_allclose(mean, 255 * np.arange(n) / (n - 1), atol=10)
    assert np.all(np.diff(mean) > 12)  # in the order written: no frame dropped or repeated
    if W % 2 or H % 2:  # the padding is black
        assert max(g[H:, :].mean() if H % 2 else g[:, W:].mean() for g in got) < 40
