"""Training: `system.DepthPoseSystem` (forward + the loss terms of the paper's eq. full);
the optimisation loop lives in `trainer`."""
