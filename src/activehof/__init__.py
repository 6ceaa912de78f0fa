"""activehof: learned active view planning and multi-view 3D reconstruction (Active-HOF).

Conventions (see docs/conventions.md): world frame z up, metres; camera frame is OpenCV's
(+x right, +y down, +z forward); poses are 4x4 ``camera_to_world`` transforms.
"""

__version__ = "0.1.0"
