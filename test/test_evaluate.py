"""sugarl-eval: visibility from a segmentation render, the gaze point, and metrics.json of a checkpoint
against the random-view and fixed-view baselines from both start views."""
from __future__ import annotations

import json

import numpy as np

from factories import TINY
import pytest

from sim_bridge.env import make_env
from sugarl_ros.core.agents.drq import SugarlAgent
from sugarl_ros.core.camera import in_view
from sugarl_ros.core.config import AgentConfig
from sim_bridge.backends.robosuite_eval import camera_of
from sugarl_ros.core.camera import gaze_point
from sugarl_ros.tools.evaluate import main
from sugarl_ros.tools.results import CUBE_START


def test_the_segmentation_sees_arm_gripper_and_cube_from_sideview_and_none_of_them_looking_away():
    for yaw, visible in ((0.0, True), (60.0, False)):
        env = make_env(start_yaw_deg=yaw)
        try:
            obs, _ = env.reset(seed=0)
            # the training curves' geometric test (docs/results.md) agrees: the cube's start in view or not
            assert np.abs(env.body_position(env.robosuite_env.cube.root_body) - CUBE_START).max() < 0.035
            assert in_view(obs["pose"], env.intrinsics, obs["rgb"].shape[1], obs["rgb"].shape[0], CUBE_START) == visible
            seg, parts = env.segmentation(), env.part_geoms()
            counts = {name: int(np.isin(seg, ids).sum()) for name, ids in parts.items()}
            assert all(len(ids) for ids in parts.values()), parts
            if visible:
                assert counts["arm"] > 300 and counts["gripper"] > 10 and counts["object"] > 5, counts
                assert (seg >= 0).mean() > 0.9, "table and floor are geoms too"
            else:
                assert counts == {"gripper": 0, "arm": 0, "object": 0}, counts
        finally:
            env.close()


def test_the_gaze_point_is_where_the_optical_axis_meets_the_table():
    down = np.eye(4)
    down[:3, :3] = np.diag([1.0, -1.0, -1.0])      # optical z pointing down
    down[:3, 3] = [0.3, -0.2, 2.0]
    np.testing.assert_allclose(gaze_point(down, 0.8), [0.3, -0.2, 0.8])
    up = down.copy()
    up[:3, :3] = np.eye(3)
    assert gaze_point(up, 0.8) is None


@pytest.mark.slow
def test_metrics_json_compares_the_checkpoints_with_random_fixed_and_raster_views_from_both_start_views(tmp_path):
    for seed, motor in ((0, "learned"), (1, "random")):   # the diagnostic random arm moves alike in every row
        SugarlAgent(7, 48, AgentConfig(**TINY, motor_policy=motor),
                    seed=seed).save(tmp_path / f"agent{seed}.pt")
    checkpoints = [str(tmp_path / "agent0.pt"), str(tmp_path / "agent1.pt")]
    assert main([*checkpoints, "--out", str(tmp_path / "eval"), "--episodes", "2", "--horizon", "16"]) == 0
    report = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    results = report["results"]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "eval" / "tensorboard"), size_guidance={"images": 0, "scalars": 0})
    events.Reload()
    assert set(events.Tags()["images"]) == {"eval/gaze_map", "eval/sideview/learned_camera_observations",
                                             "eval/look_away/learned_camera_observations"}
    strip = events.Images("eval/sideview/learned_camera_observations")[0]
    assert strip.step == report["updates"] and (strip.width, strip.height) == (2 * (2 * 48 + 1) - 1, 2 * 48), "every 4th of 8 steps, x2"
    for camera in ("learned", "random", "fixed", "raster"):
        (value,) = events.Scalars(f"eval/look_away/{camera}/arm_visible_fraction_iqm")
        assert value.value == pytest.approx(results[camera]["look_away"]["iqm"]["arm_visible_fraction"])
    assert set(results) == {"learned", "random", "fixed", "raster"} and len(report["checkpoints"]) == 2
    for camera in results.values():
        assert set(camera) == {"sideview", "look_away"}
        for m in camera.values():
            for key in ("mean_return", "success_rate", "gripper_in_view_rate", "arm_visible_fraction", "object_in_view_rate",
                        "motor_abs_mean"):
                assert key in m and np.isfinite(m[key])
            assert m["steps"] == 2 * 2 * 8 and 0 <= m["gripper_in_view_rate"] <= m["arm_visible_fraction"] <= 1
            assert len(m["seeds"]) == 2 and len(m["per_episode"]["arm_visible_fraction"]) == 4
            low, high = m["ci95"]["arm_visible_fraction"]
            assert low <= m["iqm"]["arm_visible_fraction"] <= high
    assert results["fixed"]["sideview"]["arm_visible_fraction"] == 1.0
    assert results["fixed"]["look_away"]["arm_visible_fraction"] == 0.0
    assert results["fixed"]["look_away"]["ci95"]["arm_visible_fraction"] == [0.0, 0.0]
    assert (tmp_path / "eval" / "gaze.png").stat().st_size > 5000
    # the (checkpoint, start view) pairs ran in worker processes above (one per core); in this process alone
    # every number comes out the same, in the same order
    assert main([*checkpoints, "--out", str(tmp_path / "eval1"), "--episodes", "2", "--horizon", "16", "--workers", "1"]) == 0
    alone = json.loads((tmp_path / "eval1" / "metrics.json").read_text())["results"]
    for camera, views in results.items():
        for view, m in views.items():
            assert m["per_episode"] == alone[camera][view]["per_episode"], (camera, view)
            assert np.allclose(m["returns"], alone[camera][view]["returns"]), (camera, view)
    random_arm = {camera: results[camera]["sideview"]["seeds"][1]["motor_abs_mean"] for camera in results}
    assert len(set(random_arm.values())) == 1, f"the random arm moved differently under each camera: {random_arm}"
    assert main([str(tmp_path / "missing.pt"), "--out", str(tmp_path / "x")]) == 2


@pytest.mark.slow
def test_config_gives_the_evaluation_camera_the_limits_it_was_trained_with(tmp_path):
    """A pan camera trained with a narrowed tilt must not be evaluated with the bridge's default limits
    (1 cm of travel and 130 deg of tilt it never had): --config reads them from the launch config."""
    SugarlAgent(7, 48, AgentConfig(**TINY)).save(tmp_path / "agent.pt")
    config = tmp_path / "pan.yaml"
    config.write_text("name: pan\nnodes:\n  - name: sim_bridge\n    parameters: {camera_max_translation: 0.0001, "
                      "camera_pitch_min_deg: 10.0, camera_pitch_max_deg: 25.0, seed: '{seed}', horizon: 40}\n")
    out = tmp_path / "eval"
    assert main([str(tmp_path / "agent.pt"), "--out", str(out), "--episodes", "1", "--horizon", "8", "--config", str(config)]) == 0
    report = json.loads((out / "metrics.json").read_text())
    assert report["camera"]["pitch_min_deg"] == 10.0 and report["camera"]["pitch_max_deg"] == 25.0
    assert report["camera"]["max_translation"] == 0.0001 and report["config"] == str(config)
    overridden = camera_of(config, ["nodes.sim_bridge.parameters.camera_pitch_min_deg=12.0"])["camera"]
    assert overridden.pitch_min_deg == 12.0, "a --set of the training run reaches the evaluation camera too"
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes:\n  - name: sim_bridge\n    parameters: {camera_pitch_min_deg: 50.0, camera_pitch_max_deg: 20.0}\n")
    with pytest.raises(ValueError, match="bad.yaml.*pitch"):
        camera_of(bad)
    assert main([str(tmp_path / "agent.pt"), "--out", str(out), "--config", str(bad)]) == 2


def test_the_iqm_and_its_ci_come_from_rliable_over_the_episodes():
    from sugarl_ros.core.stats import iqm_ci as interval_estimates

    scores = [0.0] * 5 + [0.5] * 10 + [1.0] * 5       # the outer quarters drop out: IQM 0.5
    iqm, (low, high) = interval_estimates(scores)
    assert iqm == 0.5 and low < 0.5 < high <= 1.0
    assert interval_estimates(scores) == interval_estimates(scores), "a fixed bootstrap seed: reports repeat"
