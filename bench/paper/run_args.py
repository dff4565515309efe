"""The paper protocol's command line: its parser and the validation of every argument
before any work starts (``UsageError`` with the reason; ``run.main`` exits 2 on it)."""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from bench.paper.protocol import (
    DEFAULT_MISTAKE_KIND,
    MISTAKE_KINDS,
    OVERSEER_MODELS,
    PRODUCT_DEFAULT,
    MistakeKind,
    OverseerModel,
)
from bench.paper.results_files import PAPER_RESULTS
from bench.paper.seeding import MAX_SEEDS, RESERVED_SEEDS
from bench.paper.sweep import SWEEP_FILE
from core.learn import Method, UnknownMethodError
from core.model.checkpoint import CheckpointError, load_checkpoint

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = PAPER_RESULTS


class UsageError(Exception):
    """A command-line argument that cannot be used; the message says why."""


@dataclass(frozen=True)
class RunArgs:
    """The validated command line."""

    seeds: list[int]
    methods: list[str]
    novice: Path
    out: Path
    quick: bool
    workers: int
    eval_greedy: bool
    eval_episodes: int | None
    online: bool
    overseer_mistake_rate: float = 0.0
    overseer_mistake_kind: MistakeKind = DEFAULT_MISTAKE_KIND
    further_seeds: list[int] = field(default_factory=list)
    sweep: bool = False
    save_raw: Path | None = None
    from_raw: Path | None = None
    overseer_models: tuple[OverseerModel, ...] = OVERSEER_MODELS


def default_novice_path() -> Path:
    """The shipped novice checkpoint (core/model/novice/novice.pt)."""
    try:
        from core.model import novice  # the product package that ships the weights
    except ImportError as e:
        raise UsageError(f"no shipped novice checkpoint ({e}); pass --novice PATH") from None
    return novice.novice_path()


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser (``--help`` documents every option)."""
    p = argparse.ArgumentParser(
        prog="spar bench paper",
        description=(
            "Run the SPAR-H paper's simulated protocol: HITL data from the novice and the "
            "scripted overseer, sequential retraining of every method, the two "
            "evaluations, the reward-estimate figures, the online scenario; over several "
            "seeds. Writes report.md, results.json and PNG figures."
        ),
    )
    p.add_argument("--seeds", type=int, default=5, help="number of independent seeds (>= 1)")
    p.add_argument("--first-seed", type=int, default=0, help="seeds are first..first+N-1")
    p.add_argument(
        "--methods",
        default=",".join(m.value for m in Method),
        help="comma-separated methods; 'default' is the product default "
        f"({PRODUCT_DEFAULT}) (default: the paper's seven and the product default)",
    )
    p.add_argument(
        "--further-seeds",
        type=int,
        default=None,
        help="seeds after the reported ones on which only the novice and the product "
        "default run, a check that no choice used (default 5; 1 with --quick)",
    )
    p.add_argument(
        "--overseer-models",
        default=",".join(OVERSEER_MODELS),
        help="comma-separated overseer models that decide the HITL data "
        f"(default: {','.join(OVERSEER_MODELS)})",
    )
    p.add_argument(
        "--save-raw",
        type=Path,
        default=None,
        metavar="PATH",
        help="also pickle the raw per-seed records to PATH (to re-render with --from-raw)",
    )
    p.add_argument(
        "--from-raw",
        type=Path,
        default=None,
        metavar="PATH",
        help="skip the protocol: analyse and render the records saved by --save-raw",
    )
    p.add_argument(
        "--sweep",
        action="store_true",
        help="instead of the protocol: the update-budget sweep of every method on the "
        f"seeds reserved for choosing ({RESERVED_SEEDS.start}..{RESERVED_SEEDS.stop - 1}); "
        f"writes {SWEEP_FILE} and sweep.png into --out",
    )
    p.add_argument("--novice", type=Path, default=None, help="novice checkpoint (default: shipped)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    p.add_argument("--quick", action="store_true", help="1 seed, short episodes (smoke test)")
    p.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes"
    )
    p.add_argument(
        "--eval-policy",
        choices=("sample", "greedy"),
        default="sample",
        help="evaluation action choice (seeded either way)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help="the paper protocol's sampled episodes per (checkpoint, IC), averaged (default 2; "
        "1 with --quick); the product protocol flies its own (ProductSettings.eval_episodes)",
    )
    p.add_argument("--no-online", action="store_true", help="skip the online scenario")
    p.add_argument(
        "--overseer-mistake-rate",
        type=float,
        default=0.0,
        metavar="P",
        help="probability in [0, 1] that the scripted overseer errs on a needed "
        "intervention, in the HITL data and the online scenario (default 0: near-perfect)",
    )
    p.add_argument(
        "--overseer-mistake-kind",
        choices=MISTAKE_KINDS,
        default=DEFAULT_MISTAKE_KIND,
        help="what a mistake is: miss the intervention, override with a random action, "
        f"or either at random (default {DEFAULT_MISTAKE_KIND})",
    )
    return p


def parse_methods(text: str) -> list[str]:
    """Canonical method names from a comma-separated list, in order, without repeats."""
    names: list[str] = []
    for part in text.split(","):
        if not part.strip():
            continue
        if part.strip().lower() == "default":
            part = PRODUCT_DEFAULT
        try:
            name = Method.parse(part).value
        except UnknownMethodError as e:
            raise UsageError(str(e)) from None
        if name not in names:
            names.append(name)
    if not names:
        raise UsageError("--methods is empty; give at least one method")
    return names


def _caller_path(path: Path) -> Path:
    # `spar bench paper` runs us inside the checkout; a relative path typed by the user
    # means their own directory, which the CLI passes in SPAR_CALLER_CWD.
    base = os.environ.get("SPAR_CALLER_CWD")
    return path if path.is_absolute() or not base else Path(base) / path


def validate(ns: argparse.Namespace) -> RunArgs:
    """Check every argument before any work starts; ``UsageError`` says what is wrong."""
    if ns.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {ns.seeds}")
    n_seeds = 1 if ns.quick else ns.seeds  # --quick is one seed by definition
    first = RESERVED_SEEDS.start if ns.sweep and ns.first_seed == 0 else ns.first_seed
    n_further = 0 if ns.sweep else (ns.further_seeds if ns.further_seeds is not None else 5)
    if ns.quick and ns.further_seeds is None and not ns.sweep:
        n_further = 1
    if n_further < 0:
        raise UsageError(f"--further-seeds must be >= 0, got {n_further}")
    if first < 0 or first + n_seeds + n_further > MAX_SEEDS:
        raise UsageError(
            f"seeds must lie in [0, {MAX_SEEDS}), got {first}..{first + n_seeds + n_further - 1}"
        )
    all_seeds = range(first, first + n_seeds + n_further)
    if ns.sweep:
        if any(s not in RESERVED_SEEDS for s in all_seeds):
            raise UsageError(
                f"--sweep runs on the reserved seeds {RESERVED_SEEDS.start}.."
                f"{RESERVED_SEEDS.stop - 1} only, got {all_seeds.start}..{all_seeds.stop - 1}"
            )
    elif any(s in RESERVED_SEEDS for s in all_seeds):
        raise UsageError(
            f"seeds {RESERVED_SEEDS.start}..{RESERVED_SEEDS.stop - 1} are reserved for choosing "
            f"(--sweep); a reported run cannot use them, got {all_seeds.start}.."
            f"{all_seeds.stop - 1}"
        )
    if ns.eval_episodes is not None and ns.eval_episodes < 1:
        raise UsageError(f"--eval-episodes must be >= 1, got {ns.eval_episodes}")
    if ns.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {ns.workers}")
    rate = ns.overseer_mistake_rate
    if not (math.isfinite(rate) and 0.0 <= rate <= 1.0):
        raise UsageError(f"--overseer-mistake-rate must be in [0, 1], got {rate}")
    if ns.overseer_mistake_kind not in MISTAKE_KINDS:  # argparse checks it; callers may not
        raise UsageError(
            f"--overseer-mistake-kind must be one of {', '.join(MISTAKE_KINDS)}, "
            f"got {ns.overseer_mistake_kind!r}"
        )
    methods = parse_methods(ns.methods)
    named = tuple(dict.fromkeys(m.strip() for m in ns.overseer_models.split(",") if m.strip()))
    known: dict[str, OverseerModel] = {m: m for m in OVERSEER_MODELS}
    if not named or any(m not in known for m in named):
        raise UsageError(
            f"--overseer-models must name some of {', '.join(OVERSEER_MODELS)}, got "
            f"{ns.overseer_models!r}"
        )
    models = tuple(known[m] for m in named)  # in the order given
    novice = _caller_path(ns.novice) if ns.novice is not None else default_novice_path()
    out = _caller_path(ns.out)
    if not novice.is_file():
        raise UsageError(f"novice checkpoint not found: {novice}")
    try:
        load_checkpoint(novice)
    except CheckpointError as e:
        raise UsageError(f"novice checkpoint unusable: {e}") from None
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a directory")
    if ns.from_raw is not None and not _caller_path(ns.from_raw).is_file():
        raise UsageError(f"--from-raw {ns.from_raw} is not a file")
    return RunArgs(
        seeds=list(range(first, first + n_seeds)),
        further_seeds=list(range(first + n_seeds, first + n_seeds + n_further)),
        sweep=ns.sweep,
        save_raw=_caller_path(ns.save_raw) if ns.save_raw else None,
        from_raw=_caller_path(ns.from_raw) if ns.from_raw else None,
        overseer_models=models,
        methods=methods,
        novice=novice,
        out=out,
        quick=ns.quick,
        workers=ns.workers,
        eval_greedy=ns.eval_policy == "greedy",
        eval_episodes=ns.eval_episodes,
        online=not ns.no_online,
        overseer_mistake_rate=float(rate),
        overseer_mistake_kind=ns.overseer_mistake_kind,
    )
