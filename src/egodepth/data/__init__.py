"""From KITTI raw / KITTI odometry / image folders to training batches.

The prepared format, written by `egodepth prepare` and read by `SnippetDataset`:

    PREPARED/
      train.txt, val.txt    one target frame a line: "<sequence> <frame index>"; only
                            frames with enough neighbours for the longest snippet (5)
      summary.json          what was prepared, what was skipped and why
      <sequence>/           e.g. 2011_09_26_drive_0001_sync_02 (raw, camera 02) or 09_2
        000000.png ...      frames resized to the prepared size, 8-bit RGB
        cam.txt             3x3 intrinsics of those frames, 3 lines of 3 floats
        poses.txt           optional: a line per frame, 12 floats, T_world_from_cam (KITTI)
        depth/000000.npy    optional: dense ground-truth depth, float32 [H,W] (synthetic)
        motion/000000.png   optional: moving-object mask, uint8 0/255 (synthetic)
        .done               written last: its presence marks a finished sequence
"""
