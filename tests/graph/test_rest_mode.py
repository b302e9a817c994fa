"""The "rest" motion mode: a stand-still gets CV's kinematics with a density of its own (SmootherOptions.rest_speed_m_s).

Why: with one density per mode, the held-out predictions of a real stream's stand-stills carry the moving
stretches' density (docs/noise.md: the at-rest band); a stand-still's own density is estimated from it
(``motion.psd.rest``).
"""

from __future__ import annotations

import numpy as np
import pytest

from factors.switching import _linear_rows, interval_covariance, interval_factor
from lt_graph.graph.smoother import SmootherOptions, rest_modes, smooth
from lt_graph.imm import metrics
from lt_graph.models.motion import MODELS
from lt_graph.sim import simulate

PSD = {"cv": 1e-4, "ca": 40.0, "ct": 40.0, "rest": 3e-9}


def test_the_rest_factor_is_cvs_with_its_own_density():
    rest = interval_covariance("rest", 1e-3, PSD, turn_rate_psd=25.0)
    cv = interval_covariance("cv", 1e-3, {**PSD, "cv": PSD["rest"]}, turn_rate_psd=25.0)
    np.testing.assert_array_equal(rest, cv)
    np.testing.assert_allclose(rest[:6, :6], MODELS["cv"].process_noise(1e-3, 3e-9), rtol=0, atol=0)
    for a, b in zip(_linear_rows("rest", 1e-3), _linear_rows("cv", 1e-3)):
        np.testing.assert_array_equal(a, b)
    import gtsam

    x0, x1 = np.linspace(0.1, 1.0, 10), np.linspace(0.2, 1.2, 10)
    values = gtsam.Values()
    values.insert(0, x0), values.insert(1, x1)
    f_rest = interval_factor("rest", 0, 1, 1e-3, PSD, turn_rate_psd=25.0)
    f_cv = interval_factor("cv", 0, 1, 1e-3, {**PSD, "cv": PSD["rest"]}, turn_rate_psd=25.0)
    assert f_rest.error(values) == pytest.approx(f_cv.error(values), rel=1e-12)


def _states(speeds):
    states = np.zeros((len(speeds), 10))
    states[:, 1] = speeds
    return states


def test_rest_modes_take_dwelling_stand_stills_and_forgive_a_blip():
    times = np.arange(0.0, 1.001, 0.01)  # 100 intervals of 10 ms
    speed = np.full(len(times), 0.5)
    speed[10:60] = 1e-4  # 0.49 s still
    speed[30:32] = 5e-3  # a 20 ms blip of speed noise inside it
    speed[80:90] = 1e-4  # 0.09 s still: shorter than the dwell
    modes = rest_modes(["ct"] * (len(times) - 1), _states(speed), times, 2e-3, 0.2)
    assert modes[10:59] == ["rest"] * 49
    assert modes[:10] == ["ct"] * 10 and modes[59:] == ["ct"] * (len(times) - 1 - 59)
    # a blip longer than half the dwell splits the stand-still
    speed[30:45] = 5e-3
    modes = rest_modes(["ct"] * (len(times) - 1), _states(speed), times, 2e-3, 0.2)
    assert "rest" not in modes[29:45] and modes[10:29] == ["ct"] * 19  # 0.19 s left: below the dwell
    assert modes[45:59] == ["ct"] * 14


def test_the_cube_smoothed_with_a_rest_mode():
    """The cube's 3 s stand-still at the start: its intervals in the rest mode; the path closer to the truth there
    (its density, CV's 1e-4 of 1e-4, lets the stand-still average its readings)."""
    sim = simulate("cube", seed=1000, duration_scale=0.15)
    plain = smooth(sim.log, sim.scene, SmootherOptions(progress=False))
    rest = smooth(sim.log, sim.scene, SmootherOptions(progress=False, rest_speed_m_s=2e-3))
    times = np.asarray(rest.model.epoch_times)
    modes = np.array(rest.model.interval_modes)
    standing = (times[:-1] > 0.1) & (times[1:] < 2.9)
    assert np.mean(modes[standing] == "rest") > 0.99 and not np.any(modes[times[:-1] > 3.2] == "rest")
    still = plain.path.time_s < 2.9
    errors = {name: np.linalg.norm(r.path.position_m[still] - sim.truth.position_at(r.path.time_s[still]), axis=1)
              for name, r in (("plain", plain), ("rest", rest))}
    assert np.sqrt(np.mean(errors["rest"] ** 2)) < 0.7 * np.sqrt(np.mean(errors["plain"] ** 2))
    whole = metrics.rmse(rest.path, sim.truth, np.ones(len(rest.path.time_s), bool))
    assert whole < metrics.rmse(plain.path, sim.truth, np.ones(len(plain.path.time_s), bool))


def test_the_rest_density_is_estimated_with_its_sigma_and_read_back():
    """With ``noise="estimate"`` the stand-still's density is a motion density like the others (Förstner's
    update over its intervals): ``motion.psd.rest`` with its sigma, far below CV's; a parameters.json gives it
    back to a later smooth."""
    from lt_graph.graph.noise_estimation import estimate_noise
    from lt_graph.io.parameters import ParameterSet
    from lt_graph.models.noise import noise_model_from_parameters

    sim = simulate("cube", seed=1001, duration_scale=0.1)
    estimate = estimate_noise(sim.log, sim.scene, SmootherOptions(progress=False, rest_speed_m_s=2e-3),
                              predictive=0, max_iterations=3)
    named = {p.name: p for p in estimate.parameters}
    rest = named["motion.psd.rest"]
    assert rest.sigma is not None and 0 < rest.sigma < rest.value
    moving = [named[f"motion.psd.{m}"].value for m in ("cv", "ca", "ct") if f"motion.psd.{m}" in named]
    assert moving and rest.value < 1e-3 * min(moving)
    model = noise_model_from_parameters(ParameterSet(tuple(estimate.parameters)), sim.scene)
    assert model.psd["rest"] == pytest.approx(rest.value)


def test_smooth_cli_takes_rest_speed(tmp_path, capsys):
    from lt_graph.cli import main
    from lt_graph.sim import write_simulation

    write_simulation(tmp_path, simulate("cube", seed=1002, duration_scale=0.05))
    code = main(["smooth", str(tmp_path / "log.csv"), "--scene", str(tmp_path / "scene.toml"), "--out",
                 str(tmp_path / "out"), "--rest-speed", "0.002"])
    assert code == 0, capsys.readouterr().err
    assert (tmp_path / "out" / "path.csv").is_file()
    with pytest.raises(SystemExit) as stop:  # argparse's usage error: exit 2, nothing written
        main(["smooth", str(tmp_path / "log.csv"), "--scene", str(tmp_path / "scene.toml"), "--out",
              str(tmp_path / "bad"), "--rest-speed", "-1"])
    assert stop.value.code == 2 and not (tmp_path / "bad").exists()


def test_rest_runs_keep_a_margin_at_their_ends():
    times = np.arange(0.0, 1.0005, 1e-3)  # 1000 intervals of 1 ms
    speed = np.full(len(times), 0.5)
    speed[100:600] = 1e-4  # still from 0.1 s to 0.6 s: intervals 100..598 are still at both ends
    modes = rest_modes(["ct"] * (len(times) - 1), _states(speed), times, 2e-3, 0.2, 0.0195)
    rest = np.flatnonzero(np.array(modes) == "rest")
    # intervals starting at least 19.5 ms after 0.1 s and ending at least 19.5 ms before 0.599 s
    np.testing.assert_array_equal(rest, np.arange(120, 579))
    assert modes[100:120] == ["ct"] * 20 and modes[579:599] == ["ct"] * 20
