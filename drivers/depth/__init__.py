"""Depth camera driver (kind ``depth``): a depth image stream on ``/depth/image`` + ``/depth/camera_info``.

Sources: ``twin://NAME`` (a simulated depth camera registered with :func:`.twin.register_twin`, e.g. the
scene simulator's Kinect model; ``twin://pattern`` is built in) and ``openni2://[INDEX]`` (a Kinect / Xtion /
Orbbec sensor through OpenCV's ``CAP_OPENNI2`` backend, when the installed OpenCV was built with it). See
docs/sim.md (section "Depth camera").
"""
