import bz2
import doctest
import importlib
import io
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from torchrl_mtc.metrics import (
    IntervalEstimate,
    action_predictability,
    benjamini_hochberg,
    compare_means,
    compressed_size,
    difference_interval,
    holm,
    interquartile_mean,
    mean_confidence_interval,
    normalise_by_best_mean,
    normalise_by_largest,
    performance_profiles,
    permutation_test,
    plot_frame_strips,
    plot_interval_curves,
    plot_interval_estimates,
    plot_learning_curves,
    plot_normalised_sizes,
    plot_performance_profiles,
    plot_robustness_curves,
    plot_trajectories,
    results_table_markdown,
    trajectory_compressibility,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def _periodic_actions(num_trajectories, num_steps, generator):
    """Unit-circle actions: a_{t+k} is a fixed rotation of a_t."""
    t = torch.arange(float(num_steps))
    phase = torch.rand(num_trajectories, 1, generator=generator) * 2 * torch.pi
    return torch.stack([torch.sin(0.3 * t + phase), torch.cos(0.3 * t + phase)], dim=-1)


class TestCompressibility:
    def test_constant_smaller_than_random(self, rng):
        constant = compressed_size(np.full((1000, 9), 0.5), np.full((1000, 2), -0.2))
        random = compressed_size(rng.uniform(-1, 1, (1000, 9)), rng.uniform(-1, 1, (1000, 2)))
        assert constant < random

    def test_matches_paper_procedure(self, rng):
        states, actions = rng.normal(size=(1000, 9)), rng.uniform(-1, 1, (1000, 2))
        buffer = io.BytesIO()
        np.save(buffer, np.round(np.concatenate([states, actions], axis=1), 1))
        assert compressed_size(states, actions) == len(bz2.compress(buffer.getvalue()))

    def test_rounding_hides_differences_below_half_a_decimal(self, rng):
        # Grid values away from zero, so that rounding never produces -0.0.
        states = rng.integers(1, 10, (1000, 4)) / 10
        actions = rng.integers(1, 10, (1000, 2)) / 10
        noisy_states = states + rng.uniform(-0.04, 0.04, states.shape)
        noisy_actions = actions + rng.uniform(-0.04, 0.04, actions.shape)
        assert compressed_size(states, actions) == compressed_size(noisy_states, noisy_actions)
        assert compressed_size(states, actions, decimals=3) != compressed_size(
            noisy_states, noisy_actions, decimals=3
        )

    def test_dtype_is_fixed(self, rng):
        states, actions = rng.uniform(-1, 1, (500, 3)), rng.uniform(-1, 1, (500, 1))
        as_float32 = compressed_size(states.astype(np.float32), actions.astype(np.float32))
        assert as_float32 == compressed_size(states, actions)
        assert compressed_size(states, actions, dtype=np.float32) != as_float32

    def test_size_ignores_memory_order(self, rng):
        states, actions = rng.uniform(-1, 1, (1000, 9)), rng.uniform(-1, 1, (1000, 2))
        row_major = compressed_size(states, actions)
        assert compressed_size(np.asfortranarray(states), np.asfortranarray(actions)) == row_major

    def test_trajectory_read_back_by_pandas_gives_its_logged_size(self):
        pandas = pytest.importorskip("pandas")
        run = RESULTS / "walker_stand" / "runs" / "walker_stand_mtc_fast_dual_seed0"
        frame = pandas.read_csv(run / "trajectory.csv")
        states = frame.filter(regex=r"^state_").to_numpy()
        actions = frame.filter(regex=r"^action_").to_numpy()
        assert not states.flags.c_contiguous  # what pandas gives: column-major
        logged = pandas.read_csv(run / "compressibility.csv").query("trajectory == 0")
        assert compressed_size(states, actions) == int(logged["compressed_bytes"].item()) == 4888

    def test_torch_input_and_batches(self, rng):
        states, actions = rng.normal(size=(3, 200, 5)), rng.normal(size=(3, 200, 2))
        sizes = trajectory_compressibility(
            zip(torch.as_tensor(states), torch.as_tensor(actions), strict=True)
        )
        expected = [compressed_size(s, a) for s, a in zip(states, actions, strict=True)]
        assert sizes.dtype == np.int64
        np.testing.assert_array_equal(sizes, expected)

    def test_normalise_by_largest(self):
        sizes = {"mtc": [[50.0, 10.0], [60.0, 20.0]], "sac": [[100.0, 5.0]]}
        normalised = normalise_by_largest(sizes)
        np.testing.assert_allclose(normalised["mtc"], [[0.5, 0.5], [0.6, 1.0]])
        np.testing.assert_allclose(normalised["sac"], [[1.0, 0.25]])
        assert normalise_by_largest({"mtc": [1.0, 4.0]})["mtc"].shape == (2,)

    @pytest.mark.parametrize(
        "states, actions, match",
        [
            (np.zeros((0, 3)), np.zeros((0, 1)), "empty trajectory: states has 0 steps"),
            (np.zeros((10, 3)), np.zeros((9, 1)), "different lengths: 10 != 9"),
            (np.zeros((10, 3, 1)), np.zeros((10, 1)), r"states has shape \(10, 3, 1\)"),
        ],
    )
    def test_bad_trajectory(self, states, actions, match):
        with pytest.raises(ValueError, match=match):
            compressed_size(states, actions)

    def test_bad_inputs(self):
        with pytest.raises(ValueError, match="dtype must be a floating dtype, got int64"):
            compressed_size(np.zeros((5, 1)), np.zeros((5, 1)), dtype=np.int64)
        with pytest.raises(ValueError, match="trajectories is empty"):
            trajectory_compressibility([])
        with pytest.raises(ValueError, match="different numbers of tasks"):
            normalise_by_largest({"mtc": np.ones((3, 2)), "sac": np.ones((3, 1))})


class TestPredictability:
    kwargs = {"hidden": 64, "epochs": 30, "batch_size": 256}

    def test_periodic_more_predictable_than_noise(self):
        generator = torch.Generator().manual_seed(0)
        periodic = _periodic_actions(10, 200, generator)
        noise = torch.rand(10, 200, 2, generator=generator) * 2 - 1
        periodic_nll = action_predictability(periodic, **self.kwargs)
        noise_nll = action_predictability(noise.numpy(), **self.kwargs)
        assert sorted(periodic_nll) == [3, 5, 8, 10]
        for horizon in (3, 5, 8, 10):
            assert periodic_nll[horizon] < noise_nll[horizon] - 3.0
        # A Gaussian fit to U(-1, 1)^2 has entropy log(2 pi e / 3) = 1.74 nats.
        assert noise_nll[3] == pytest.approx(np.log(2 * np.pi * np.e / 3), abs=0.2)

    def test_seeded_and_leaves_global_rng_alone(self):
        actions = _periodic_actions(6, 50, torch.Generator().manual_seed(1))
        torch.manual_seed(123)
        expected_next = torch.rand(1)
        torch.manual_seed(123)
        first = action_predictability(actions, horizons=(2,), hidden=16, epochs=3, seed=4)
        assert torch.rand(1) == expected_next
        assert first == action_predictability(actions, horizons=(2,), hidden=16, epochs=3, seed=4)
        assert first != action_predictability(actions, horizons=(2,), hidden=16, epochs=3, seed=5)

    @pytest.mark.parametrize(
        "shape, kwargs, match",
        [
            ((4, 10, 2), {"horizons": (10,)}, "horizon 10 must be smaller than .* T=10"),
            ((4, 10, 2), {"horizons": (3, 0)}, "horizon 0 must be positive"),
            ((4, 10, 2), {"horizons": (-2,)}, "horizon -2 must be positive"),
            ((4, 0, 2), {"horizons": (1,)}, "empty trajectory"),
            ((10, 2), {"horizons": (1,)}, r"actions has shape \(10, 2\)"),
            ((1, 10, 2), {"horizons": (1,)}, "need at least one training trajectory"),
            ((4, 10, 2), {"holdout_fraction": 1.0, "horizons": (1,)}, "holdout_fraction"),
        ],
    )
    def test_bad_input(self, shape, kwargs, match):
        with pytest.raises(ValueError, match=match):
            action_predictability(torch.zeros(shape), **kwargs)


class TestStatistics:
    def test_confidence_interval_matches_scipy(self):
        sample = np.array([2.0, 4.0, 4.0, 5.0, 9.0])
        for confidence in (0.9, 0.95):
            mean, half_width = mean_confidence_interval(sample, confidence=confidence)
            lower, upper = stats.t.interval(
                confidence, df=sample.size - 1, loc=sample.mean(), scale=stats.sem(sample)
            )
            assert mean == pytest.approx(4.8)
            assert (mean - half_width, mean + half_width) == pytest.approx((lower, upper))

    def test_confidence_interval_per_task(self):
        scores = np.array([[1.0, 10.0], [2.0, 30.0], [3.0, 20.0]])
        mean, half_width = mean_confidence_interval(scores)
        np.testing.assert_allclose(mean, [2.0, 20.0])
        np.testing.assert_allclose(
            half_width, stats.t.ppf(0.95, 2) * np.array([1.0, 10.0]) / 3**0.5
        )

    def test_confidence_interval_bad_input(self):
        with pytest.raises(ValueError, match="at least 2 samples along axis 0, got 1"):
            mean_confidence_interval([1.0])
        with pytest.raises(ValueError, match="confidence must be in \\(0, 1\\), got 90"):
            mean_confidence_interval([1.0, 2.0], confidence=90)

    def test_compare_means_is_welchs_test(self):
        mtc, sac = np.array([822.0, 619.0, 700.0]), np.array([571.0, 462.0, 765.0, 600.0])
        result = compare_means(mtc, sac)
        welch = stats.ttest_ind(mtc, sac, equal_var=False)
        assert (result.t, result.p_value) == pytest.approx((welch.statistic, welch.pvalue))
        assert result.dof == pytest.approx(welch.df)
        assert result.ci == pytest.approx(mean_confidence_interval(mtc)[1])
        assert not result.intervals_separate and not result.separates
        # disjoint intervals separate even where the test is undefined (no spread at all)
        constant = compare_means([1.0, 1.0], [2.0, 2.0])
        assert np.isnan(constant.p_value) and constant.intervals_separate and constant.separates
        # overlapping intervals, yet Welch's test separates at 0.1
        close = compare_means([10.0, 11.0, 12.0], [12.0, 13.0, 14.0])
        assert not close.intervals_separate and close.p_value < 0.1 and close.separates
        assert not compare_means([10.0, 11.0, 12.0], [12.0, 13.0, 14.0], significance=0.05).separates
        with pytest.raises(ValueError, match="significance must be in \\(0, 1\\), got 10"):
            compare_means(mtc, sac, significance=10)
        with pytest.raises(ValueError, match="at least 2 samples along axis 0, got 1"):
            compare_means([1.0], sac)

    def test_normalise_by_best_mean(self):
        scores = {"mtc": [[8.0, 1.0], [12.0, 3.0]], "sac": [[4.0, 4.0], [6.0, 4.0]]}
        normalised = normalise_by_best_mean(scores)
        np.testing.assert_allclose(normalised["mtc"], [[0.8, 0.25], [1.2, 0.75]])
        np.testing.assert_allclose(normalised["sac"], [[0.4, 1.0], [0.6, 1.0]])
        with pytest.raises(ValueError, match="must be positive"):
            normalise_by_best_mean({"mtc": [0.0, 0.0]})
        with pytest.raises(ValueError, match="scores is empty"):
            normalise_by_best_mean({})

    def test_interquartile_mean(self):
        ranks = np.tile(np.arange(1.0, 101.0)[:, None], (1, 3))
        with_outlier = ranks.copy()
        with_outlier[-1, 0] = 1e6
        state = np.random.get_state()
        estimates = interquartile_mean({"a": ranks, "b": with_outlier}, reps=200, seed=0)
        assert np.array_equal(np.random.get_state()[1], state[1])
        for method in ("a", "b"):
            point, lower, upper = estimates[method]
            assert point == pytest.approx(50.5)
            assert lower < point < upper
        assert interquartile_mean({"a": ranks}, reps=200, seed=0)["a"] == estimates["a"]

    def test_performance_profiles(self):
        profile = performance_profiles({"mtc": np.eye(4)}, [-0.5, 0.5, 1.5], reps=100)["mtc"]
        np.testing.assert_allclose(profile.fraction, [1.0, 0.25, 0.0])
        assert np.all(profile.lower <= profile.fraction)
        assert np.all(profile.fraction <= profile.upper)
        with pytest.raises(ValueError, match=r"taus must be a non-empty 1-D array"):
            performance_profiles({"mtc": np.eye(4)}, [])

    def test_results_table_markdown(self):
        scores = {
            "MTC": [[980.0, 180.0], [990.0, 190.0]],
            "SAC": [[950.0, 100.0], [960.0, 102.0]],
        }
        table = results_table_markdown(scores, ["Finger Spin", "Acrobot Swingup"])
        assert table == (
            "| Task | MTC | SAC |\n"
            "| --- | --- | --- |\n"
            "| Finger Spin | **985 ± 32** | **955 ± 32** |\n"
            "| Acrobot Swingup | **185 ± 32** | 101 ± 6 |\n"
        )
        with pytest.raises(ValueError, match="got 1 task names for 2 tasks"):
            results_table_markdown(scores, ["Finger Spin"])


class TestConfirmatoryStatistics:
    @pytest.mark.parametrize("alternative", ["greater", "less", "two-sided"])
    def test_exact_permutation_test_matches_scipy(self, rng, alternative):
        a, b = rng.normal(1.0, 1.0, 5), rng.normal(0.0, 1.0, 5)
        ours = permutation_test(a, b, alternative=alternative)
        theirs = stats.permutation_test(
            (a, b), lambda x, y: x.mean() - y.mean(), permutation_type="independent",
            alternative=alternative, n_resamples=np.inf,
        )
        assert ours.exact and ours.splits == 252
        assert ours.difference == pytest.approx(a.mean() - b.mean())
        assert ours.p_value == pytest.approx(theirs.pvalue)

    def test_smallest_p_of_five_against_five_is_one_in_252(self):
        result = permutation_test([6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0], alternative="greater")
        assert result.p_value == pytest.approx(1 / 252)
        assert permutation_test([6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0], alternative="less").p_value == 1.0

    def test_monte_carlo_beyond_max_splits(self, rng):
        a, b = rng.normal(0.5, 1.0, 8), rng.normal(0.0, 1.0, 8)
        exact = permutation_test(a, b, alternative="greater")
        sampled = permutation_test(a, b, alternative="greater", max_splits=5000, seed=1)
        assert exact.exact and exact.splits == 12870
        assert not sampled.exact and sampled.splits == 5000
        assert sampled.p_value == pytest.approx(exact.p_value, abs=0.02)
        assert sampled == permutation_test(a, b, alternative="greater", max_splits=5000, seed=1)

    def test_difference_interval_is_welchs(self, rng):
        a, b = rng.normal(1.0, 2.0, 4), rng.normal(0.0, 1.0, 6)
        interval = difference_interval(a, b, confidence=0.9)
        welch = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.9)
        assert (interval.lower, interval.upper) == pytest.approx((welch.low, welch.high))
        assert difference_interval([1.0, 1.0], [0.0, 0.0]) == IntervalEstimate(1.0, 1.0, 1.0)

    def test_holm_and_benjamini_hochberg(self):
        p = np.array([0.04, 0.001, np.nan, 0.03, 0.2])
        np.testing.assert_allclose(holm(p), [0.09, 0.004, np.nan, 0.09, 0.2])
        adjusted = benjamini_hochberg(p)
        assert np.isnan(adjusted[2])
        np.testing.assert_allclose(adjusted[~np.isnan(p)], stats.false_discovery_control(p[~np.isnan(p)]))

    @pytest.mark.parametrize(
        "call, match",
        [
            (lambda: permutation_test([1.0], [1.0, 2.0]), "samples needs at least 2 values, got 1"),
            (lambda: permutation_test([1.0, 2.0], [1.0, 2.0], alternative="up"), "alternative must be"),
            (lambda: permutation_test([1.0, 2.0], [1.0, 2.0], max_splits=0), "max_splits must be a positive"),
            (lambda: difference_interval([1.0, 2.0], [1.0, 2.0], confidence=1.5), r"confidence must be in \(0, 1\)"),
            (lambda: holm([0.5, 1.5]), r"p-values must be in \[0, 1\]"),
        ],
    )
    def test_bad_inputs(self, call, match):
        with pytest.raises(ValueError, match=match):
            call()


class TestPlots:
    @staticmethod
    def _assert_png(path):
        data = path.read_bytes()
        assert data.startswith(PNG_MAGIC)
        assert len(data) > 1000

    def test_plots_write_png(self, tmp_path, rng):
        t = np.linspace(0.0, 20.0, 300)[:, None]
        states = {"mtc": np.hstack([np.sin(t), np.cos(t)]), "sac": rng.normal(size=(300, 2))}
        actions = {"mtc": np.sin(2 * t), "sac": rng.uniform(-1, 1, (300, 1))}
        scores = {"mtc": rng.uniform(0.8, 1.0, (5, 4)), "sac": rng.uniform(0.5, 1.0, (5, 4))}
        profiles = performance_profiles(scores, np.linspace(0.0, 1.0, 11), reps=50)
        paths = [
            plot_trajectories(
                states, actions, tmp_path / "traj.png", state_dims=(0, 1), action_dims=(0,)
            ),
            plot_robustness_curves([0.02, 0.04, 0.06, 0.08], scores, tmp_path / "robust.png"),
            plot_normalised_sizes(scores, ["a", "b", "c", "d"], tmp_path / "sizes.png"),
            plot_interval_estimates(
                {"mtc": IntervalEstimate(0.9, 0.85, 0.95), "sac": IntervalEstimate(0.7, 0.6, 0.8)},
                tmp_path / "nested" / "iqm.png",
            ),
            plot_performance_profiles(profiles, tmp_path / "profiles.png"),
            plot_learning_curves([10_000, 20_000, 30_000, 40_000], scores, tmp_path / "curves.png"),
            plot_interval_curves([3, 5, 8, 10], scores, tmp_path / "nll.png", xlabel="t"),
            plot_frame_strips(
                {"mtc": rng.integers(0, 255, (3, 24, 32, 3), dtype=np.uint8),
                 "sac": np.zeros((3, 24, 32, 3), np.uint8)},
                tmp_path / "frames.png",
                steps=[0, 20, 40],
            ),
        ]
        for path in paths:
            self._assert_png(path)

    def test_plots_bad_input(self, tmp_path):
        with pytest.raises(ValueError, match=r"state dimension 3 is out of range for 'mtc'"):
            plot_trajectories(
                {"mtc": np.zeros((10, 2))},
                {"mtc": np.zeros((10, 1))},
                tmp_path / "t.png",
                state_dims=(3,),
            )
        with pytest.raises(ValueError, match="different methods"):
            plot_trajectories(
                {"mtc": np.zeros((10, 2))}, {"sac": np.zeros((10, 1))}, tmp_path / "t.png"
            )
        with pytest.raises(ValueError, match=r"has 2 points but x has shape \(3,\)"):
            plot_robustness_curves([0.1, 0.2, 0.3], {"mtc": np.ones((4, 2))}, tmp_path / "r.png")
        with pytest.raises(ValueError, match="must contain its point estimate"):
            plot_interval_estimates({"mtc": IntervalEstimate(0.5, 0.6, 0.9)}, tmp_path / "i.png")
        frames = np.zeros((2, 8, 8, 3), np.uint8)
        with pytest.raises(ValueError, match=r"the same number of frames, got \{'mtc': 2, 'sac': 1\}"):
            plot_frame_strips({"mtc": frames, "sac": frames[:1]}, tmp_path / "f.png")
        with pytest.raises(ValueError, match="got 3 steps for 2 frames per method"):
            plot_frame_strips({"mtc": frames}, tmp_path / "f.png", steps=[0, 1, 2])
        with pytest.raises(ValueError, match=r"has shape \(2, 8, 8\); expected \[n, height, width, 3\]"):
            plot_frame_strips({"mtc": frames[..., 0]}, tmp_path / "f.png")
        assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("module", ["statistics", "compressibility", "predictability", "plots"])
def test_docstring_examples_run(module: str) -> None:
    result = doctest.testmod(
        importlib.import_module(f"torchrl_mtc.metrics.{module}"), optionflags=doctest.NORMALIZE_WHITESPACE
    )
    assert result.attempted > 0 and result.failed == 0
