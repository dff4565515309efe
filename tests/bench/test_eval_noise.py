"""bench.paper.eval_noise: the evaluation's episode count per IC, chosen on reserved seeds."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.paper.eval_noise import (
    EVAL_NOISE_FILE,
    choose_episodes,
    eval_episodes_check,
    main,
    noise_summary,
    noise_table,
    read_eval_noise,
    variance_components,
)
from bench.paper.product import ProductSettings
from bench.paper.product_report import _eval_noise
from bench.paper.results_files import PAPER_RESULTS


def _components(final: dict[int, float | None], heldout: dict[int, float | None]) -> dict[str, Any]:
    return {
        "final": {"inflation": {str(k): f for k, f in final.items()}},
        "heldout": {"inflation": {str(k): f for k, f in heldout.items()}},
    }


def test_the_choice_is_the_fewest_episodes_within_the_tolerance_on_both_ic_sets() -> None:
    # Inflation falling as on the reserved seeds: 1.32 at one episode, 1.07 at five.
    falling = _components(
        {1: 1.32, 3: 1.12, 5: 1.07, 6: 1.06}, {1: 1.36, 3: 1.13, 5: 1.08, 6: 1.07}
    )
    assert choose_episodes(falling) == 5
    assert choose_episodes(falling, tolerance=1.15) == 3
    # No sampling noise to speak of: one episode is as good as six.
    assert choose_episodes(_components({1: 1.02, 6: 1.0}, {1: 1.05, 6: 1.01})) == 1
    # Held-out noisier: it decides.
    assert choose_episodes(_components({1: 1.0, 2: 1.0, 6: 1.0}, {1: 1.4, 2: 1.2, 6: 1.05})) == 6
    # All noise (no between-seed variance left): the most episodes measured.
    assert choose_episodes(_components({1: None, 4: None}, {1: None, 4: None})) == 4
    with pytest.raises(ValueError, match="no episode counts"):
        choose_episodes(_components({}, {}))


def _records(
    rng: np.random.Generator, noise: float, seed_sd: float = 5.0, n_seeds: int = 8, k: int = 4
) -> list[dict[str, Any]]:
    """Learned = novice + 20 + a per-seed effect, with per-episode noise on both."""
    out = []
    for _ in range(n_seeds):
        effect = rng.normal(0, seed_sd)
        novice = [[20 + rng.normal(0, noise) for _ in range(k)] for _ in range(5)]
        learned = [[40 + effect + rng.normal(0, noise) for _ in range(k)] for _ in range(5)]
        out.append(
            {
                "learned": {"final": learned, "heldout": learned},
                "novice": {"final": novice, "heldout": novice},
            }
        )
    return out


def test_the_table_nests_episodes_and_pairs_seeds() -> None:
    rng = np.random.default_rng(0)
    recs = _records(rng, noise=15.0)
    table = noise_table(recs, 4)
    assert sorted(table, key=int) == ["1", "2", "3", "4"]
    # k = 1 is the first episode of each IC only.
    first = np.mean([np.mean([ic[0] for ic in r["learned"]["final"]]) for r in recs])
    assert table["1"]["final"]["learned"] == pytest.approx(first)
    assert table["4"]["final"]["versus_novice"]["mean"] == pytest.approx(20.0, abs=6.0)
    assert table["4"]["final"]["ratio"] == pytest.approx(
        table["4"]["final"]["learned"] / table["4"]["final"]["novice"]
    )


def test_the_components_separate_sampling_noise_from_the_seeds_spread() -> None:
    rng = np.random.default_rng(1)
    # Episode sd 15 on each side: the paired difference's variance is 2 x 225 per episode,
    # a seed's mean over 5 ICs at one episode 90; seeds' own sd 5 -> variance 25.
    recs = _records(rng, noise=15.0, seed_sd=5.0, n_seeds=400, k=4)
    comp = variance_components(recs)["final"]
    assert comp["sampling_var_one_episode"] == pytest.approx(90.0, rel=0.1)
    assert comp["between_seed_var"] == pytest.approx(25.0, rel=0.35)
    inflation = comp["inflation"]
    assert inflation["1"] > inflation["2"] > inflation["4"] > 1.0
    assert inflation["1"] == pytest.approx(np.sqrt((25 + 90) / 25), rel=0.2)
    # Noise-free episodes: no inflation at all, and one episode is the choice.
    calm = variance_components(_records(rng, noise=0.0, seed_sd=5.0))
    assert calm["heldout"]["inflation"]["1"] == pytest.approx(1.0)
    assert choose_episodes(calm) == 1
    # No seed effect and loud episodes: the spread is (about) all noise.
    loud = variance_components(_records(rng, noise=30.0, seed_sd=0.0, n_seeds=400))
    assert loud["final"]["between_seed_var"] < 0.2 * loud["final"]["sampling_var_one_episode"]
    with pytest.raises(ValueError, match=">= 2 episodes"):
        variance_components(_records(rng, noise=1.0, k=1))


def test_the_check_fails_on_a_count_that_is_not_the_choice() -> None:
    record = {"choice": 3, "seeds": [190, 191], "quick": False}
    assert eval_episodes_check(record, 3)["matches"] is True
    assert eval_episodes_check(record, 1)["matches"] is False
    assert eval_episodes_check(None, 3)["matches"] is None
    # The sweep whose choice the report carries must have flown the same count.
    assert eval_episodes_check(record, 3, sweep_eval_episodes=3)["matches"] is True
    assert eval_episodes_check(record, 3, sweep_eval_episodes=1)["matches"] is False


def test_the_committed_record_is_the_product_protocols_count() -> None:
    record = read_eval_noise(PAPER_RESULTS)
    assert record is not None, f"{EVAL_NOISE_FILE} is committed beside the other records"
    assert not record["quick"]
    assert all(190 <= s <= 199 for s in record["seeds"])  # chosen on reserved seeds only
    assert choose_episodes(record["components"]) == record["choice"]
    assert eval_episodes_check(record, ProductSettings().eval_episodes)["matches"] is True


def test_the_report_says_where_the_count_comes_from_and_whether_it_matches() -> None:
    record = {
        "seeds": [190, 191],
        "episodes": 2,
        "quick": False,
        "tolerance": 1.1,
        "table": {},
        "components": _components({1: 1.3241, 2: 1.05}, {1: None, 2: 1.08}),
        "choice": 2,
    }
    good = "\n".join(_eval_noise(noise_summary(record, 2)))
    assert "1: 1.32 / -; 2: 1.05 / 1.08" in good
    assert "within 10 %" in good and "**2**" in good and "flies 2: matches" in good
    bad = "\n".join(_eval_noise(noise_summary(record, 1)))
    assert "flies 1: does not match" in bad
    old_sweep = "\n".join(_eval_noise(noise_summary(record, 2, sweep_eval_episodes=1)))
    assert "the product sweep flew 1: does not match" in old_sweep
    assert _eval_noise(noise_summary(None, 2)) == []


def test_a_quick_run_writes_its_record(tmp_path: Path) -> None:
    assert main(["--quick", "--seeds", "190-191", "--episodes", "2", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / EVAL_NOISE_FILE).read_text())
    assert record["quick"] and record["seeds"] == [190, 191]
    assert record["choice"] == choose_episodes(record["components"])
    assert set(record["components"]["final"]["inflation"]) == {"1", "2"}
    rec = record["records"][0]
    assert len(rec["learned"]["final"]) == len(rec["novice"]["heldout"]) == 5
    assert all(len(ic) == 2 for ic in rec["learned"]["heldout"])
    assert rec["labels"] > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seeds", "5-6"], "reserved seeds 190..199 only"),
        (["--episodes", "1"], "--episodes must be >= 2"),
        (["--seeds", "190-190"], "at least 2 seeds"),
        (["--workers", "0"], "--workers must be >= 1"),
        (["--seeds", "abc"], "invalid literal"),
    ],
)
def test_bad_arguments_get_a_message_not_a_run(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / EVAL_NOISE_FILE).exists()
