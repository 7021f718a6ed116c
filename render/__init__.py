"""talkinghead outputs: images (OpenImageIO), video with audio (PyAV), progress.

May import ``runtime``; never imports ``conformation``. Submodules are imported on use
(``from render.video import VideoWriter``) so that ``import render`` stays cheap.
"""
