"""Multi-camera calibration from board images (``scapecap calibrate``, issue 2 section 4).

API map
-------
- :mod:`scapecap.calib.board`: :class:`Board` (charuco or checkerboard), ``read_board(path)``,
  ``default_board()`` (= ``calib/charuco_7x5.yaml``), ``write_board_image(path, board)``. Board frame:
  origin at corner 0, x along the corner rows, z into the printed face; the floor board gives the
  world as ``x_world = FLOOR_BOARD_TO_WORLD @ x_board`` (z up out of the face).
- :mod:`scapecap.calib.synthetic`: ``random_board_poses(rng, n, floor_first=True, board=, cameras=)``
  -> list of (4, 4) ``T_world_board``; ``render_board_images(board, cameras, poses, rng)`` ->
  {camera name: [(H, W) uint8, ...]}; ``write_board_images(folder, images)`` -> ``folder/<cam>/000.png``;
  lower level ``board_texture``, ``camera_rays``, ``render_board_view``; ``ring_cameras`` (a test rig).
- :mod:`scapecap.calib.detect`: ``detect_board(board, image) -> (Detection | None, reason)``.
- :mod:`scapecap.calib.calibrate`: ``calibrate_folder(board, folder)``, ``detect_all`` +
  ``calibrate_rig`` -> :class:`CalibrationResult` (``cameras``, per-camera ``reports``,
  ``metadata()`` for the calibration file, ``warnings``); ``camera_errors(estimated, truth)``.
- :mod:`scapecap.calib.cli`: click commands ``command`` (calibrate) and ``convert_command``.
"""
