"""bench() smoke test on a tiny toy take: the rows have the expected fields and sane values."""

from scapecap.background.bench import bench


def test_bench_rows():
    rows = bench(frames=2, size_wh=(160, 120), synth=False)
    names = [r["name"] for r in rows]
    assert any("horprasert camera-frames/s" in n for n in names)
    assert any("mog2 IoU cam3" in n for n in names)
    for r in rows:
        assert set(r) >= {"name", "value", "unit", "target"}
    ious = [r["value"] for r in rows if "horprasert IoU" in r["name"]]
    assert len(ious) == 4 and all(0.8 < v <= 1.0 for v in ious)
    rate = [r["value"] for r in rows if "horprasert camera-frames/s" in r["name"]][0]
    assert rate > 0
