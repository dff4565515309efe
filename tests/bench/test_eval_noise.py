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
)
from bench.paper.product import ProductSettings
from bench.paper.product_report import _eval_noise
from bench.paper.results_files import PAPER_RESULTS


def _row(final: float, heldout: float) -> dict[str, Any]:
    return {"final": {"sd_difference": final}, "heldout": {"sd_difference": heldout}}


def test_the_choice_is_the_fewest_episodes_near_the_least_spread() -> None:
    # Spread falls to the seeds' own by k = 3 (the shape the reserved seeds show).
    falling = {
        "1": _row(14.7, 15.5),
        "2": _row(12.3, 11.5),
        "3": _row(10.8, 10.7),
        "6": _row(11.4, 11.1),
    }
    assert choose_episodes(falling) == 3
    # No sampling noise to speak of: one episode is as good as six.
    flat = {"1": _row(10.0, 10.0), "2": _row(10.5, 9.8), "6": _row(9.9, 10.1)}
    assert choose_episodes(flat) == 1
    # Both IC sets must be near their least: held-out needs k = 6 here.
    heldout_noisy = {"1": _row(10.0, 20.0), "2": _row(10.0, 15.0), "6": _row(10.0, 10.0)}
    assert choose_episodes(heldout_noisy) == 6
    with pytest.raises(ValueError, match="empty"):
        choose_episodes({})


def _records(rng: np.random.Generator, noise: float, n_seeds: int = 6) -> list[dict[str, Any]]:
    """Learned = novice + 20 per seed, with a seed effect and per-episode noise."""
    out = []
    for _ in range(n_seeds):
        seed_effect = rng.normal(0, 5)
        novice = [[20 + seed_effect + rng.normal(0, noise) for _ in range(4)] for _ in range(5)]
        learned = [[40 + seed_effect + rng.normal(0, noise) for _ in range(4)] for _ in range(5)]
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
    # The seed effect cancels in the paired difference; the episode noise shrinks with k.
    assert table["4"]["final"]["sd_difference"] < table["1"]["final"]["sd_difference"]
    assert table["4"]["final"]["versus_novice"]["mean"] == pytest.approx(20.0, abs=6.0)
    assert table["4"]["final"]["ratio"] == pytest.approx(
        table["4"]["final"]["learned"] / table["4"]["final"]["novice"]
    )
    # Without episode noise the difference is exactly 20 on every seed.
    exact = noise_table(_records(rng, noise=0.0), 2)
    assert exact["1"]["heldout"]["sd_difference"] == pytest.approx(0.0, abs=1e-9)
    assert choose_episodes(exact) == 1


def test_the_check_fails_on_a_count_that_is_not_the_choice() -> None:
    record = {"choice": 3, "seeds": [190, 191], "quick": False}
    assert eval_episodes_check(record, 3)["matches"] is True
    assert eval_episodes_check(record, 1)["matches"] is False
    assert eval_episodes_check(None, 3)["matches"] is None


def test_the_committed_record_is_the_product_protocols_count() -> None:
    record = read_eval_noise(PAPER_RESULTS)
    assert record is not None, f"{EVAL_NOISE_FILE} is committed beside the other records"
    assert not record["quick"]
    assert all(190 <= s <= 199 for s in record["seeds"])  # chosen on reserved seeds only
    assert choose_episodes(record["table"]) == record["choice"]
    assert eval_episodes_check(record, ProductSettings().eval_episodes)["matches"] is True


def test_the_report_says_where_the_count_comes_from_and_whether_it_matches() -> None:
    record = {
        "seeds": [190, 191],
        "episodes": 2,
        "quick": False,
        "tolerance": 1.1,
        "table": {"1": _row(14.66, 15.5), "2": _row(10.0, 10.0)},
        "choice": 2,
    }
    good = "\n".join(_eval_noise(noise_summary(record, 2)))
    assert "14.66 / 15.50" in good and "**2**" in good and "flies 2: matches" in good
    bad = "\n".join(_eval_noise(noise_summary(record, 1)))
    assert "flies 1: does not match" in bad
    assert _eval_noise(noise_summary(None, 2)) == []


def test_a_quick_run_writes_its_record(tmp_path: Path) -> None:
    assert main(["--quick", "--seeds", "190-190", "--episodes", "2", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / EVAL_NOISE_FILE).read_text())
    assert record["quick"] and record["seeds"] == [190]
    assert record["choice"] in (1, 2)
    (rec,) = record["records"]
    assert len(rec["learned"]["final"]) == len(rec["novice"]["heldout"]) == 5
    assert all(len(ic) == 2 for ic in rec["learned"]["heldout"])
    assert rec["labels"] > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seeds", "5-6"], "reserved seeds 190..199 only"),
        (["--episodes", "1"], "--episodes must be >= 2"),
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
