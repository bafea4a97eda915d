"""End to end (slow): a full-size take like the example one; its board images calibrate the rig."""

import pytest

from scapecap.body import assets


@pytest.mark.slow
@pytest.mark.skipif(not assets.assets_available(), reason="anny 0.6.2 wheel missing (run `make assets`)")
def test_board_images_calibrate_the_rig(tmp_path):
    from scapecap.calib.board import read_board
    from scapecap.calib.calibrate import calibrate_folder, camera_errors
    from scapecap.io.calibration import read_calibration
    from scapecap.synth.take import synthesize_take

    root = tmp_path / "take"
    synthesize_take(root, n_cameras=4, n_frames=1, motion="walk", seed=7, boards=20)
    truth = read_calibration(root / "calibration.yaml")
    result = calibrate_folder(read_board(root / "boards" / "board.yaml"), root / "boards")
    assert result.floor_image == "000"
    errors = camera_errors(result.cameras, truth)
    assert len(errors) == 4
    for row in errors:
        assert row["focal_pct"] < 1.0 and row["centre_mm"] < 30 and row["rotation_deg"] < 0.5, row
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    per_frame = sum(p.stat().st_size for p in root.rglob("000000.p*") if "boards" not in p.parts)
    assert size + 4 * per_frame < 12e6  # the 5-frame example take stays under 12 MB
