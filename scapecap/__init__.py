"""scapecap: detailed human shape and pose from multi-view silhouettes.

Conventions (see DESIGN.md): meters, radians, pixels; world +Z up with the floor at z = 0;
OpenCV camera frames, ``x_cam = R @ x_world + t``; multi-view arrays camera-first.
"""

__version__ = "0.1.0"
