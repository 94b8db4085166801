"""What a training run leaves to read: ``OUT/learning_curve.png`` and ``OUT/card.md``, from its logs."""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["learning_curve", "read_csv", "write_card"]

CURVE_FILE = "learning_curve.png"


def read_csv(path: Path) -> list[dict[str, float]]:
    """The numeric columns of a CSV log (empty cells become NaN)."""
    with path.open(newline="", encoding="utf-8") as handle:
        return [
            {k: float(v) if v not in ("", None) else math.nan for k, v in row.items()} for row in csv.DictReader(handle)
        ]


def _training_returns(out: Path) -> tuple[list[float], list[float]]:
    """(timesteps, mean episode return) of the training rollouts, over every segment of a resumed run."""
    rows = [row for path in sorted((out / "logs").glob("from-*/progress.csv")) for row in read_csv(path)]
    rows = [r for r in rows if math.isfinite(r.get("rollout/ep_rew_mean", math.nan))]
    rows.sort(key=lambda r: r["time/total_timesteps"])
    return [r["time/total_timesteps"] for r in rows], [r["rollout/ep_rew_mean"] for r in rows]


def learning_curve(out: str | Path) -> Path:
    """Plot the training return and the test-split evaluation (success and collision rates) against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    evaluations = read_csv(out / "eval.csv") if (out / "eval.csv").exists() else []
    steps, returns = _training_returns(out)
    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    left.plot(steps, returns, color="tab:blue", label="training episodes (mean of the last 100)")
    if evaluations:
        left.plot([e["timesteps"] for e in evaluations], [e["mean_return"] for e in evaluations], "o-",
                  color="tab:orange", label="test-split evaluation")  # fmt: skip
    left.set(xlabel="env steps", ylabel="episode return", title="Return")
    left.legend(fontsize=8)
    for key, colour in (("goal_rate", "tab:green"), ("collision_rate", "tab:red"), ("wall_rate", "tab:gray")):
        right.plot([e["timesteps"] for e in evaluations], [e[key] for e in evaluations], "o-", color=colour,
                   label=key.replace("_rate", ""))  # fmt: skip
    episodes = int(evaluations[-1]["episodes"]) if evaluations else 0
    right.set(xlabel="env steps", ylabel="fraction of episodes", ylim=(-0.02, 1.02),
              title=f"Test-split evaluation ({episodes} random scenarios)")  # fmt: skip
    right.legend(fontsize=8)
    path = out / CURVE_FILE
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _fmt(value: Any) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def write_card(out: str | Path, metadata: Mapping[str, Any], *, stopped_by_clock: bool = False) -> Path:
    """``OUT/card.md``: how the policy was trained (command, steps, wall time, seed, observation) and its last
    test-split evaluation; benchmark results are added beside it by ``docs/planners.md``'s scoring command."""
    out = Path(out)
    train, encoder, evaluation = metadata["train_config"], metadata["encoder"], metadata.get("eval") or {}
    forecast = encoder["forecast"] or "none (no forecast in the observation)"
    lines = [
        f"# Learned planner `{out.name}` ({metadata['algo'].upper()})",
        "",
        f"- Command: `{metadata['command']}`",
        f"- Env steps: {metadata['timesteps']} of {train['timesteps']} asked"
        + (" (stopped by the --max-minutes wall-clock limit)" if stopped_by_clock else ""),
        f"- Wall time: {metadata['wall_s']:.0f} s; seed {metadata['seed']}; {train['envs']} envs in processes",
        f"- Code: commit {metadata.get('commit', 'unknown')}; data: the locomotion clips of the catalog's train "
        "split (CMU subjects and Bandai Namco styles the test split never shows, `docs/data.md`)",
        f"- Scenarios: random `{train['scenario_kind']}` scenarios of the train split; evaluation on "
        f"{train['eval_episodes']} random scenarios of the test split every {train['eval_every']} steps",
        f"- Observation: {encoder['people']} nearest people, {encoder['frames']} frames each, joints "
        f"{', '.join(encoder['joints']) if encoder['joints'] else 'all 17 (nav17)'}; forecast: {forecast}",
        f"- Learning curve: [{CURVE_FILE}]({CURVE_FILE}); logs: `eval.csv`, `logs/*/progress.csv`",
        "",
        "## Last test-split evaluation",
        "",
        "| " + " | ".join(evaluation) + " |",
        "| " + " | ".join("---" for _ in evaluation) + " |",
        "| " + " | ".join(_fmt(v) for v in evaluation.values()) + " |",
        "",
    ]
    path = out / "card.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
