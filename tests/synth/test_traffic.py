"""Traffic options: default worlds unchanged, a lead car that keeps pace, pace masks."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from egodepth.cli import build_parser, main
from egodepth.commands.synth import TRAFFIC_NAMES, traffic_from_args
from egodepth.synth import TRAFFIC_PRESETS, Traffic, synthesize
from egodepth.synth import trajectory as tr
from egodepth.synth import world as W
from egodepth.synth.generate import trajectory_start
from egodepth.synth.pace import PACE_SPEED_MPS, pace_pixels, pace_vehicles

SIZE = (208, 64)


def _stop_and_go(n=120):
    """A straight drive at 10 m/s that brakes to a stop, waits and drives off again:
    T_world_from_imu [n,4,4] and the speed [n]."""
    t = np.arange(n) * tr.DT
    v = np.interp(t, [0, 3, 5, 7, 9, 12], [10, 10, 0, 0, 8, 8])
    x = np.concatenate([[0.0], np.cumsum(v[1:] * tr.DT)])
    z = np.zeros(n)
    return tr.make_poses(x, z, np.full(n, tr.IMU_HEIGHT), z, z, z), v


def _world(T, seed=0, traffic=None):
    return W.build_world(T, np.random.default_rng([seed, 0]), traffic,
                         None if traffic is None else np.random.default_rng([seed, 0, 7]))


def test_options_never_draw_from_the_worlds_generator():
    T = tr.procedural_trajectory(40, np.random.default_rng([1, 0]))
    a_rng, b_rng = np.random.default_rng([1, 0]), np.random.default_rng([1, 0])
    tr.procedural_trajectory(40, a_rng)
    tr.procedural_trajectory(40, b_rng)
    a = W.build_world(T, a_rng)
    b = W.build_world(T, b_rng, Traffic(lead_car=1.0, parked=2.0, oncoming=0.5),
                      np.random.default_rng([1, 0, 7]))
    assert a_rng.bit_generator.state == b_rng.bit_generator.state
    assert a.texture_seed == b.texture_seed
    np.testing.assert_array_equal(a.lighting.sun_dir, b.lighting.sun_dir)
    # facades, sidewalks, signs, poles and trees stay; only the parked cars differ
    keep = np.isin(a.static.box_mat, [W.M_FACADE, W.M_SIDEWALK, W.M_SIGN])
    keep_b = np.isin(b.static.box_mat, [W.M_FACADE, W.M_SIDEWALK, W.M_SIGN])
    np.testing.assert_array_equal(a.static.boxes[keep], b.static.boxes[keep_b])
    np.testing.assert_array_equal(a.static.cyls, b.static.cyls)
    np.testing.assert_array_equal(a.static.spheres, b.static.spheres)
    assert (b.static.box_mat == W.M_CAR).sum() > (a.static.box_mat == W.M_CAR).sum()
    # the default cars are all there, plus the lead car (the oncoming ones: half of them)
    ahead = [v.s[0] for v in a.vehicles if not v.oncoming]
    assert sum(not v.oncoming for v in b.vehicles) == len(ahead) + 1


def test_default_options_keep_the_world_and_others_need_their_generator():
    T, _ = _stop_and_go(30)
    a, b = _world(T), W.build_world(T, np.random.default_rng([0, 0]), Traffic())
    np.testing.assert_array_equal(a.static.boxes, b.static.boxes)
    assert [v.s.tolist() for v in a.vehicles] == [v.s.tolist() for v in b.vehicles]
    with pytest.raises(ValueError, match="traffic_rng"):
        W.build_world(T, np.random.default_rng(0), Traffic(lead_car=1.0))
    for bad in (dict(lead_car=1.5), dict(parked=-1.0), dict(oncoming=float("nan"))):
        with pytest.raises(ValueError, match=next(iter(bad))):
            Traffic(**bad)


def test_lead_car_keeps_pace_and_stops_with_the_ego_car():
    T, v = _stop_and_go()
    world = _world(T, traffic=Traffic(lead_car=1.0))
    lead = world.vehicles[-1]
    assert not lead.oncoming and lead.d == -W.LANE_OFFSET
    s_ego = W.ego_arc_length(world.road, T[:, :2, 3])
    gap = lead.s - s_ego
    assert 7.5 <= gap.min() and gap.max() <= 22.0
    assert np.all(np.diff(lead.s) >= 0)
    v_lead = np.gradient(lead.s, tr.DT)
    stopped = v < 0.05
    # it waits at the light and drives off first, up to its reaction time (1.2 s) earlier
    waits = stopped & np.roll(stopped, -13)  # (a frame more: central differences)
    assert waits.sum() >= 7 and np.abs(v_lead[waits]).max() < 0.1
    assert np.abs(v_lead[stopped]).max() > 1.0
    assert 7.5 <= gap[waits].min() <= 9.5  # at the standstill gap
    # the other cars ahead in the ego lane queue in front of it
    for other in world.vehicles[:-1]:
        if not other.oncoming:
            assert np.all(other.s - lead.s >= 10.0 - 1e-9)
    # moving with the camera while cruising and stopped, not while braking
    pace = pace_vehicles(world, T)[-1]
    assert pace[:20].all() and pace[waits].all()
    braking = (np.arange(len(v)) * tr.DT > 3.3) & (np.arange(len(v)) * tr.DT < 4.0)
    assert not pace[braking].any()
    assert PACE_SPEED_MPS == 1.0


def test_lead_car_probability_and_presets():
    T, _ = _stop_and_go(20)
    n = len(_world(T).vehicles)
    got = [len(_world(T, seed=s, traffic=Traffic(lead_car=0.5)).vehicles) - n_s
           for s, n_s in ((s, len(_world(T, seed=s).vehicles)) for s in range(24))]
    assert set(got) == {0, 1} and 4 < sum(got) < 20
    assert len(_world(T, traffic=Traffic(lead_car=1.0)).vehicles) == n + 1
    assert TRAFFIC_PRESETS["default"] == Traffic() and Traffic().is_default
    assert tuple(TRAFFIC_PRESETS) == TRAFFIC_NAMES
    assert all(t.pace_mask for k, t in TRAFFIC_PRESETS.items() if k != "default")


def test_parked_multiplier_scales_the_density():
    assert W._parked_probability(1.0) == pytest.approx(W.PARKED_P)
    assert W._parked_probability(0.0) == 0.0 and W._parked_probability(10.0) == 1.0
    T, _ = _stop_and_go(120)
    counts = {m: np.mean([(_world(T, s, Traffic(parked=m)).static.box_mat == W.M_CAR).sum()
                          for s in range(3)]) for m in (0.5, 1.0, 2.0)}
    assert counts[0.5] < 0.75 * counts[1.0] and counts[2.0] > 1.5 * counts[1.0]
    fewer = _world(T, traffic=Traffic(oncoming=0.0)).vehicles
    assert not any(v.oncoming for v in fewer)
    more = _world(T, traffic=Traffic(oncoming=2.0)).vehicles
    assert sum(v.oncoming for v in more) == 2 * sum(v.oncoming for v in _world(T).vehicles)


def test_drives_take_separate_stretches_of_a_poses_file():
    assert [trajectory_start(d, 8, 150, 4541) for d in range(8)] == list(range(0, 1200, 150))
    starts = [trajectory_start(d, 8, 150, 271) for d in range(8)]  # sequence 04
    assert starts[0] == 0 and starts[-1] == 271 - 150
    assert len(set(starts)) == 8 and np.ptp(np.diff(starts)) <= 1


def test_pace_masks_written_only_when_asked(tmp_path):
    kw = dict(layout="both", drives=1, frames=4, size=SIZE, seed=2, stereo=False,
              velodyne=False)
    plain = synthesize(tmp_path / "plain", **kw, traffic=Traffic(lead_car=1.0))
    assert not list(plain.out.rglob("pace_*"))
    s = synthesize(tmp_path / "pace", **kw, traffic=Traffic(lead_car=1.0, pace_mask=True))
    gt = s.raw_root / "2011_09_26" / "2011_09_26_drive_0001_sync" / "egodepth_gt"
    found = 0
    for f in range(4):
        motion = np.asarray(Image.open(gt / "motion_02" / f"{f:010d}.png")) > 127
        pace = np.asarray(Image.open(gt / "pace_02" / f"{f:010d}.png")) > 127
        assert not (pace & ~motion).any()
        found += pace.sum()
        odo = s.odometry_root / "sequences" / "00" / "egodepth_gt" / "pace_2" / f"{f:06d}.png"
        assert odo.read_bytes() == (gt / "pace_02" / f"{f:010d}.png").read_bytes()
    assert found > 20
    # the other files are those of the same world without masks
    for p in plain.out.rglob("*"):
        if p.is_file() and p.name != "synth_summary.json":
            assert (s.out / p.relative_to(plain.out)).read_bytes() == p.read_bytes(), p
    assert '"pace_mask": true' in (s.out / "synth_summary.json").read_text()


def test_pace_pixels_are_the_lead_cars_and_only_where_it_keeps_pace():
    from egodepth.synth import render as R
    from egodepth.synth.calib import kitti_rig

    T, _ = _stop_and_go(20)
    world = _world(T, traffic=Traffic(lead_car=1.0))
    rig = kitti_rig(SIZE)
    T_cam = T @ np.linalg.inv(rig.T_cam_from_imu(2))
    flags = pace_vehicles(world, T_cam)
    assert flags[-1].all()
    for s in (1, 2):
        view = R.render_camera(world, 5, T_cam[5], rig.K, SIZE, supersample=s)
        lead = pace_pixels(world, 5, T_cam[5], rig.K, view.depth, view.motion,
                           np.eye(len(world.vehicles), dtype=bool)[-1], s)
        assert lead.sum() > 20 and not (lead & ~view.motion).any()
        # every moving pixel is on some vehicle's boxes
        every = pace_pixels(world, 5, T_cam[5], rig.K, view.depth, view.motion,
                            np.ones(len(world.vehicles), bool), s)
        np.testing.assert_array_equal(every, view.motion)
        none = pace_pixels(world, 5, T_cam[5], rig.K, view.depth, view.motion,
                           np.zeros(len(world.vehicles), bool), s)
        assert not none.any()


def test_cli_traffic_presets_and_overrides(tmp_path, capsys):
    parser = build_parser()
    args = parser.parse_args(["synth", "--out", "x", "--traffic", "light", "--lead-car", "0.7"])
    assert traffic_from_args(args) == replace(TRAFFIC_PRESETS["light"], lead_car=0.7)
    args = parser.parse_args(["synth", "--out", "x", "--parked", "3", "--pace-mask"])
    assert traffic_from_args(args) == Traffic(parked=3.0, pace_mask=True)
    assert traffic_from_args(parser.parse_args(["synth", "--out", "x"])) == Traffic()
    assert main(["synth", "--out", str(tmp_path / "o"), "--lead-car", "2"]) == 2
    err = capsys.readouterr().err
    assert "--lead-car" in err and "[0, 1]" in err
    assert not Path(tmp_path / "o").exists()


def test_make_world_renders_traffic_and_refuses_a_world_of_other_traffic(tmp_path):
    from egodepth import pipeline
    from egodepth.errors import InputError

    kw = dict(drives=2, frames=3, size=(48, 16), seed=0, velo_azimuth_step=4.0,
              progress=False)
    city = TRAFFIC_PRESETS["kitti-city"]
    world = pipeline.make_world(tmp_path / "w", **kw, traffic=city)
    assert list(world.raw_root.rglob("pace_02/*.png"))
    assert pipeline.make_world(tmp_path / "w", **kw, traffic=city) == world  # reused
    with pytest.raises(InputError, match="traffic"):
        pipeline.make_world(tmp_path / "w", **kw)
    with pytest.raises(InputError, match="traffic"):
        pipeline.make_world(tmp_path / "w", **kw, traffic=replace(city, lead_car=1.0))
