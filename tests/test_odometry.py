"""Wheel odometry: the noise model's moments, drift, determinism and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopmcl_env.world.odometry import OdometryConfig, OdometrySimulator, increment_variances, perturb, perturb_one
from filters.geometry import compose, odometry_to_rot_trans_rot, relative, wrap_angle
from filters.messages import OdometryIncrement

# ---------------------------------------------------------------------- configuration


@pytest.mark.parametrize("field", ["alpha1", "alpha2", "alpha3", "alpha4", "rate_hz"])
@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.1", None, True])
def test_invalid_config_names_the_setting(field: str, bad: object) -> None:
    with pytest.raises(ValueError, match=rf"odometry\.{field}"):
        OdometryConfig(**{field: bad})


def test_zero_rate_and_non_bool_fold_are_refused() -> None:
    with pytest.raises(ValueError, match=r"odometry\.rate_hz"):
        OdometryConfig(rate_hz=0.0)
    with pytest.raises(ValueError, match=r"odometry\.fold_reverse_rotations"):
        OdometryConfig(fold_reverse_rotations=1)  # type: ignore[arg-type]
    assert OdometryConfig(alpha1=0.0, alpha2=0.0, alpha3=0.0, alpha4=0.0).alpha1 == 0.0
    assert OdometryConfig(rate_hz=20).period_s == pytest.approx(0.05)


# ---------------------------------------------------------------------- the noise model
def test_increment_variances_are_the_table_5_6_formulas() -> None:
    config = OdometryConfig(alpha1=0.1, alpha2=0.2, alpha3=0.3, alpha4=0.4)
    rot1, trans, rot2 = 0.3, 0.5, -0.2
    var_rot1, var_trans, var_rot2 = increment_variances(rot1, trans, rot2, config)
    assert var_rot1 == pytest.approx(0.1 * 0.3**2 + 0.2 * 0.5**2)
    assert var_trans == pytest.approx(0.3 * 0.5**2 + 0.4 * (0.3**2 + 0.2**2))
    assert var_rot2 == pytest.approx(0.1 * 0.2**2 + 0.2 * 0.5**2)
    # broadcasting over arrays
    v1, vt, v2 = increment_variances(np.array([0.3, 0.0]), 0.5, np.array([-0.2, 1.0]), config)
    assert v1.shape == vt.shape == v2.shape == (2,)
    assert vt[1] == pytest.approx(0.3 * 0.25 + 0.4 * 1.0)


def test_reverse_rotations_are_folded_unless_disabled() -> None:
    """A short reverse move decomposes into rot1 ≈ π, rot2 ≈ −π; it is not two half turns."""
    rot1, trans, rot2 = odometry_to_rot_trans_rot([0.0, 0.0, 0.0], [-0.03, 0.0, 0.0])
    assert abs(rot1) == pytest.approx(math.pi) and trans == pytest.approx(0.03)
    folded = increment_variances(rot1, trans, rot2, OdometryConfig())
    forward = increment_variances(0.0, trans, 0.0, OdometryConfig())
    np.testing.assert_allclose(folded, forward, atol=1e-15)
    verbatim = increment_variances(rot1, trans, rot2, OdometryConfig(fold_reverse_rotations=False))
    assert verbatim[0] > 100 * folded[0]


@pytest.mark.parametrize(
    ("rot1", "trans", "rot2"),
    [(0.05, 0.03, -0.02), (0.0, 0.0, 0.17), (0.4, 0.2, 0.3), (-1.2, 0.05, 0.9)],
)
def test_perturbation_has_the_configured_moments(rot1: float, trans: float, rot2: float) -> None:
    """Mean and variance of δ̂ − δ over many draws, with tolerances from their sampling laws
    (5 standard errors: a false failure about once in 3 million runs per moment)."""
    config = OdometryConfig(alpha1=0.05, alpha2=0.02, alpha3=0.1, alpha4=0.03)
    n = 200_000
    rng = np.random.default_rng(7)
    noisy = perturb(np.full(n, rot1), np.full(n, trans), np.full(n, rot2), rng, config)
    variances = increment_variances(rot1, trans, rot2, config)
    errors = [noisy[0] - rot1, noisy[1] - trans, noisy[2] - rot2]
    for err, var in zip(errors, variances, strict=True):
        var = float(var)
        assert abs(err.mean()) <= 5 * math.sqrt(var / n)
        # the sample variance of a Gaussian has standard error var·sqrt(2/(n−1))
        assert abs(err.var(ddof=1) - var) <= 5 * var * math.sqrt(2 / (n - 1))
    # the three noise terms are independent
    if all(float(v) > 0 for v in variances):
        corr = np.corrcoef(np.stack(errors))
        assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 5 / math.sqrt(n))


def test_zero_alphas_are_noise_free() -> None:
    config = OdometryConfig(alpha1=0.0, alpha2=0.0, alpha3=0.0, alpha4=0.0)
    r1, t, r2 = perturb(
        np.array([0.1, -0.2]), np.array([0.3, 0.0]), np.array([0.0, 0.5]), np.random.default_rng(0), config
    )
    np.testing.assert_array_equal(r1, [0.1, -0.2])
    np.testing.assert_array_equal(t, [0.3, 0.0])
    np.testing.assert_array_equal(r2, [0.0, 0.5])


# ---------------------------------------------------------------------- the simulator
def arc_poses(n: int, v: float, w: float, dt: float = 0.1, start: tuple = (2.0, 3.0, 0.5)) -> np.ndarray:
    """True poses of a unicycle driving (v, w) for n steps (closed form)."""
    t = np.arange(n + 1) * dt
    x0, y0, th0 = start
    if w == 0.0:
        return np.stack([x0 + v * t * np.cos(th0), y0 + v * t * np.sin(th0), np.full_like(t, th0)], axis=1)
    th = th0 + w * t
    return np.stack([x0 + v / w * (np.sin(th) - np.sin(th0)), y0 - v / w * (np.cos(th) - np.cos(th0)),
                     wrap_angle(th)], axis=1)  # fmt: skip


def test_update_requires_reset_and_checks_its_input() -> None:
    sim = OdometrySimulator()
    rng = np.random.default_rng(0)
    with pytest.raises(RuntimeError, match="reset"):
        sim.update([0, 0, 0], [0.1, 0, 0], 0.1, rng)
    sim.reset([0.0, 0.0, 0.0], stamp=1.0)
    with pytest.raises(ValueError, match="true_after"):
        sim.update([0, 0, 0], [float("nan"), 0, 0], 1.1, rng)
    with pytest.raises(ValueError, match="true_before"):
        sim.update([0, 0], [0.1, 0, 0], 1.1, rng)
    with pytest.raises(ValueError, match="stamp"):
        sim.update([0, 0, 0], [0.1, 0, 0], 0.9, rng)
    with pytest.raises(ValueError, match="stamp"):
        sim.update([0, 0, 0], [0.1, 0, 0], float("nan"), rng)
    with pytest.raises(ValueError, match="odom_pose0"):
        sim.reset([0.0, 0.0, float("inf")], stamp=0.0)


def test_messages_chain_poses_and_stamps() -> None:
    sim = OdometrySimulator()
    rng = np.random.default_rng(1)
    truth = arc_poses(30, 0.3, 0.4)
    sim.reset([0.0, 0.0, 0.0], stamp=5.0)
    previous = None
    for k in range(30):
        msg = sim.update(truth[k], truth[k + 1], 5.0 + 0.1 * (k + 1), rng)
        assert isinstance(msg, OdometryIncrement)
        assert msg.stamp == pytest.approx(5.0 + 0.1 * (k + 1))
        if previous is None:
            assert msg.stamp_before == 5.0
            np.testing.assert_array_equal(msg.pose_before, [0.0, 0.0, 0.0])
        else:
            assert msg.stamp_before == previous.stamp
            np.testing.assert_array_equal(msg.pose_before, previous.pose)
        previous = msg
    np.testing.assert_array_equal(sim.pose, previous.pose)


def test_noise_free_odometry_is_the_true_motion_in_the_odometry_frame() -> None:
    sim = OdometrySimulator(OdometryConfig(alpha1=0.0, alpha2=0.0, alpha3=0.0, alpha4=0.0))
    truth = arc_poses(100, 0.5, -0.7)
    odom0 = np.array([-4.0, 1.0, 2.0])
    sim.reset(odom0, 0.0)
    rng = np.random.default_rng(2)
    for k in range(100):
        msg = sim.update(truth[k], truth[k + 1], 0.1 * (k + 1), rng)
        expected = compose(odom0, relative(truth[0], truth[k + 1]))
        np.testing.assert_allclose(msg.pose[:2], expected[:2], atol=1e-9)
        assert abs(wrap_angle(msg.pose[2] - expected[2])) < 1e-9
        np.testing.assert_allclose(msg.rot_trans_rot(), odometry_to_rot_trans_rot(truth[k], truth[k + 1]), atol=1e-9)


def test_message_increment_is_the_perturbed_true_increment() -> None:
    """The increment a filter reads back from the message is exactly the sampled δ̂ (same seed)."""
    config = OdometryConfig(alpha1=0.05, alpha2=0.02, alpha3=0.1, alpha4=0.03)
    sim = OdometrySimulator(config)
    sim.reset([1.0, 2.0, 0.3], 0.0)
    before, after = np.array([0.0, 0.0, 0.0]), np.array([0.2, 0.05, 0.3])
    msg = sim.update(before, after, 0.1, np.random.default_rng(11))
    expected = perturb(*odometry_to_rot_trans_rot(before, after), np.random.default_rng(11), config)
    np.testing.assert_allclose(msg.rot_trans_rot(), [float(e) for e in expected], atol=1e-12)


def test_simulated_increments_have_the_configured_moments() -> None:
    """Through the simulator (not just ``perturb``): δ̂ − δ of many one-step reports.

    The noise is kept well below the translation (δtrans ≈ 6 σ): a message carries poses, and a
    sampled δ̂trans < 0 reads back as the same motion written (δ̂rot1 + π, −δ̂trans, δ̂rot2 − π).
    """
    config = OdometryConfig(alpha1=0.05, alpha2=0.02, alpha3=0.02, alpha4=0.002)
    sim = OdometrySimulator(config)
    rng = np.random.default_rng(12)
    before, after = np.array([1.0, 1.0, 0.2]), np.array([1.15, 1.1, 0.5])
    true_inc = np.array(odometry_to_rot_trans_rot(before, after))
    n = 20_000
    samples = np.empty((n, 3))
    for i in range(n):
        sim.reset([0.0, 0.0, 0.0], 0.0)
        samples[i] = sim.update(before, after, 0.1, rng).rot_trans_rot()
    err = samples - true_inc
    err[:, [0, 2]] = wrap_angle(err[:, [0, 2]])
    variances = np.array([float(v) for v in increment_variances(*true_inc, config)])
    np.testing.assert_array_less(np.abs(err.mean(axis=0)), 5 * np.sqrt(variances / n))
    np.testing.assert_array_less(np.abs(err.var(axis=0, ddof=1) - variances), 5 * variances * math.sqrt(2 / (n - 1)))


def run_drift(seeds: range, n_steps: int, config: OdometryConfig | None = None) -> np.ndarray:
    """Position error of the odometry (frame aligned with the truth at the start) after each step."""
    truth = arc_poses(n_steps, 0.3, 0.0)
    errors = np.empty((len(seeds), n_steps))
    for j, seed in enumerate(seeds):
        rng = np.random.default_rng(seed)
        sim = OdometrySimulator(config)
        sim.reset(truth[0], 0.0)
        for k in range(n_steps):
            pose = sim.update(truth[k], truth[k + 1], 0.1 * (k + 1), rng).pose
            errors[j, k] = math.hypot(pose[0] - truth[k + 1, 0], pose[1] - truth[k + 1, 1])
    return errors


def test_drift_grows_with_distance_and_is_some_decimetres_after_60_m() -> None:
    n_steps = 2000  # 60 m at 0.3 m/s and 10 Hz
    errors = run_drift(range(40), n_steps)
    rms = np.sqrt(np.mean(errors**2, axis=0))
    checkpoints = rms[[99, 249, 499, 999, 1999]]  # 3, 7.5, 15, 30, 60 m
    assert np.all(np.diff(checkpoints) > 0), checkpoints
    assert 0.1 < rms[-1] < 1.5, rms[-1]
    assert rms[99] < 0.05


def test_same_seed_same_odometry_bit_for_bit() -> None:
    a = run_drift(range(3, 5), 300)
    b = run_drift(range(3, 5), 300)
    np.testing.assert_array_equal(a, b)
    c = run_drift(range(5, 7), 300)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("fold", [True, False])
def test_scalar_perturbation_is_the_vectorised_one_bit_for_bit(fold: bool) -> None:
    # The simulator's per-tick path (perturb_one) and the array path (perturb) must agree to the
    # bit, draws included, so that either may serve a seeded rollout.
    config = OdometryConfig(alpha1=0.05, alpha2=0.01, alpha3=0.03, alpha4=0.02, fold_reverse_rotations=fold)
    cases = np.random.default_rng(2).uniform(-3.2, 3.2, (200, 3))
    cases[:20, 1] = 0.0  # turns in place
    cases[20:40, 0] = cases[20:40, 2] = 0.0  # straight runs
    for k, (rot1, trans, rot2) in enumerate(cases):
        one = perturb_one(float(rot1), float(trans), float(rot2), np.random.default_rng(k), config)
        many = perturb(rot1, trans, rot2, np.random.default_rng(k), config)
        assert one == tuple(float(v) for v in many)
