"""The Python bindings against the native library's own behaviour (run by .ci/run)."""
import doctest
import os

import numpy as np
import pytest

import dms


def wave(frames=60, side=8):
    """A grid of side x side vertices with a travelling wave: (positions, faces)."""
    y, x = np.mgrid[0:side, 0:side].astype(np.float32)
    t = np.arange(frames, dtype=np.float32)[:, None, None]
    z = 0.2 * np.sin(0.5 * x[None] + 0.15 * t) * np.cos(0.3 * y[None])
    positions = np.stack([np.broadcast_to(x, z.shape), np.broadcast_to(y, z.shape), z], axis=-1)
    faces = []
    for j in range(side - 1):
        for i in range(side - 1):
            a = j * side + i
            faces += [[a, a + 1, a + side], [a + 1, a + side + 1, a + side]]
    return np.ascontiguousarray(positions.reshape(frames, side * side, 3), dtype=np.float32), np.array(faces, np.uint32)


def same_triangles(a, b):
    """Equal as oriented triangles: the codec keeps each triangle's orientation, not which corner
    it lists first."""
    canon = lambda t: np.array([np.roll(r, -int(np.argmin(r))) for r in t])
    return a.shape == b.shape and np.array_equal(np.sort(canon(a), axis=0), np.sort(canon(b), axis=0))


def base_len(data):
    d = dms.ProgressiveDecoder()
    d.feed(0, data[:32])
    return d.next_wanted()[1]


def test_module_doctest():
    assert doctest.testmod(dms).failed == 0


def test_round_trip_is_close_and_keeps_the_faces():
    pos, faces = wave()
    data = dms.encode(pos, faces)
    back, f = dms.decode(data)
    assert back.shape == pos.shape and back.dtype == np.float32
    assert same_triangles(f, faces)
    assert np.abs(back - pos).max() < 1e-3 * np.ptp(pos)


def test_a_budget_holds_and_a_prefix_decodes():
    pos, faces = wave()
    small = dms.encode(pos, faces, max_bytes=3000)
    assert len(small) <= 3000
    full = dms.encode(pos, faces)
    cut = base_len(full) + (len(full) - base_len(full)) // 3
    coarse, _ = dms.decode(full[:cut], prefix=True)
    fine, _ = dms.decode(full)
    assert np.abs(coarse - pos).mean() > np.abs(fine - pos).mean()
    with pytest.raises(dms.DmsError, match="truncated"):
        dms.decode(full[:cut])


def test_progressive_decoder_follows_what_it_wants():
    pos, faces = wave(frames=90)
    data = dms.encode(pos, faces, max_cluster_len=30)
    d = dms.ProgressiveDecoder()
    assert d.info() is None and d.frames() is None
    fetched = 0
    while (r := d.next_wanted()) is not None:
        events = d.feed(r[0], data[r[0] : r[1]])
        fetched += r[1] - r[0]
        assert all(e[0] in ("base", "chunk") for e in events)
    assert fetched == len(data)
    info = d.info()
    assert (info["frames"], info["vertices"], info["clusters"]) == (90, 64, 3)
    whole, _ = dms.decode(data)
    assert np.array_equal(d.frames(), whole)
    assert np.array_equal(d.frame(45), whole[45])
    assert same_triangles(d.faces(), faces)
    with pytest.raises(dms.DmsError, match="frame 90"):
        d.frame(90)


def test_a_frame_window_wants_its_cluster_and_key_only():
    pos, faces = wave(frames=90)
    data = dms.encode(pos, faces, max_cluster_len=30)
    d = dms.ProgressiveDecoder()
    d.feed(0, data[:32])
    a, b = d.next_wanted()
    d.feed(a, data[a:b])
    window = d.wanted(frames=(40, 50))
    # Cluster 1's chunks, and its key's if it is predicted (format 2.4): less than the rest.
    key = d.info()["keys"][1]
    assert key in (None, 0)
    rest = len(data) - b
    assert 0 < sum(e - s for s, e in window) < (rest if key is not None else rest / 2)
    for s, e in window:
        d.feed(s, data[s:e])
    whole, _ = dms.decode(data)
    assert np.array_equal(d.frame(45), whole[45])


def test_bad_input_is_a_named_error(tmp_path):
    pos, faces = wave()
    with pytest.raises(dms.DmsError, match="expected \\(frames, vertices, 3\\)"):
        dms.encode(pos[:, :, :2].copy(), faces)
    bad = faces.copy()
    bad[3, 1] = 999
    with pytest.raises(dms.DmsError, match="999"):
        dms.encode(pos, bad)
    with pytest.raises(dms.DmsError, match="at most one"):
        dms.encode(pos, faces, bpfv=1.0, kg=0.5)
    with pytest.raises(dms.DmsError, match="magic"):
        dms.decode(b"\x07" * 64)
    with pytest.raises(dms.DmsError):
        dms.read(str(tmp_path / "missing"))


def test_files_written_read_back(tmp_path):
    pos, faces = wave(frames=12)
    pc2 = tmp_path / "wave.pc2"
    obj = tmp_path / "frames"
    dms.write(str(obj), pos, faces)
    dms.write(str(pc2), pos, faces)
    p1, f1 = dms.read(str(obj))
    p2, f2 = dms.read(str(pc2), faces=str(sorted(obj.glob("*.obj"))[0]))
    assert np.array_equal(f1, faces) and np.array_equal(f2, faces)
    assert np.abs(p1 - pos).max() < 1e-5 and np.array_equal(p2, pos)


def test_the_readme_example_runs_as_written(tmp_path, monkeypatch):
    readme = os.path.join(os.path.dirname(__file__), "..", "..", "..", "README.md")
    block = open(readme).read().split("## Python", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["back"].shape == (120, 256, 3) and (tmp_path / "wave.pc2").exists()
