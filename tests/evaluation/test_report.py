from egodepth.evaluation.report import depth_table, pose_table, trajectory_table


def test_depth_table_layout():
    m = {"abs_rel": 0.1621, "sq_rel": 1.126, "rmse": 5.284, "rmse_log": 0.221,
         "a1": 0.823, "a2": 0.935, "a3": 0.971}
    t = depth_table({"Ours (BF+Attention)": m})
    last = t.splitlines()[-1]
    assert last == ("| Ours (BF+Attention) | No | 0.162 | 1.126 | 5.284 | 0.221 | 0.823 | "
                    "0.935 | 0.971 |")
    assert "Abs Rel" in t and "δ < 1.25³" in t


def test_pose_table_layout():
    t = pose_table({"Ours": {"09": (0.0087, 0.0054), "10": (0.0078, 0.0061)}})
    assert t.splitlines()[0] == "| Method | Seq. 09 | Seq. 10 |"
    assert t.splitlines()[-1] == "| Ours | 0.0087 ± 0.0054 | 0.0078 ± 0.0061 |"
    r = {"ate_rmse": 1, "rpe_trans_rmse": 2, "rpe_rot_rmse": 3, "t_err": 4, "r_err": 5}
    assert trajectory_table({"09": r}).splitlines()[-1].startswith("| 09 | 1.0000")
