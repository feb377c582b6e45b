"""A rendered synthetic driving world with exact ground truth, written as KITTI.

`synthesize(out, layout=..., drives=..., frames=..., size=(W, H), seed=...)` renders drives
along procedural (or KITTI odometry) trajectories and writes them in the real KITTI raw
and/or odometry layouts, plus ground truth KITTI lacks, per drive / sequence:

    raw:  <root>/2011_09_26/2011_09_26_drive_NNNN_sync/egodepth_gt/
            depth_02/%010d.npy   float32 [H,W] z-depth in metres of the rectified camera 2,
                                 0 = no depth (sky)
            depth_02/%010d.png   optional (depth_png=True): uint16 millimetres, 0 = sky
            motion_02/%010d.png  uint8 0/255, 255 = a moving vehicle
            pace_02/%010d.png    only with Traffic(pace_mask=True): uint8 0/255, 255 = a
                                 vehicle moving with the camera (pace.PACE_SPEED_MPS)
            poses_02.txt         T_world_from_cam02 per frame (12 floats), world = the
                                 drive's first camera-02 frame (first line = identity)
            (_03 likewise: both cameras are written unless stereo=False)
          <root>/test_files_eigen.txt, <root>/test_scenes_eigen.txt (the test drives),
          <root>/static_frames.txt (frames where the car stands; prepare reads both lists)
    odometry: <root>/sequences/NN/egodepth_gt/{depth_2,motion_2}/%06d.{npy,png},
          poses_2.txt; <root>/poses/NN.txt = rectified cam 0 poses in its first frame;
          <root>/test_sequences.txt (the held-out sequences; prepare reads it).

Modules: trajectory (drives, oxts encoding), world (the street), traffic (its Traffic
options and moving vehicles), render (the camera), raycast (the ray caster), shading
(textures and light), velodyne (the scan), pace (vehicles moving with the camera), calib
(the 2011_09_26 rig), writers (file formats), preview (contact sheet).
"""

from egodepth.synth.generate import LAYOUTS, SynthSummary, synthesize
from egodepth.synth.traffic import TRAFFIC_PRESETS, Traffic

__all__ = ["LAYOUTS", "TRAFFIC_PRESETS", "SynthSummary", "Traffic", "synthesize"]
