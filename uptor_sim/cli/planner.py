"""``uptor-sim train-planner``: train a PPO or SAC planner in ``HumanNav-v0`` (the optional ``rl`` extra)."""

from __future__ import annotations

import argparse
import shlex
from typing import Any

from uptor_sim.cli.args import output_folder, positive_float, positive_int


def _joints(text: str) -> tuple[str, ...]:
    return tuple(name.strip() for name in text.split(",") if name.strip())


def register(commands: Any, bench: Any) -> None:
    train = commands.add_parser(
        "train-planner", help="train a learned planner (PPO or SAC) on random scenarios; writes OUT/policy.zip"
    )
    train.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    train.add_argument("--timesteps", type=positive_int, default=200_000, help="env steps over all envs")
    train.add_argument("--envs", type=positive_int, default=2, help="environments, one process each (default 2)")
    train.add_argument(
        "--forecast",
        default="none",
        help="what forecast the policy observes: none, constant_velocity, uptor, oracle or a checkpoint PATH",
    )
    train.add_argument(
        "--scenario-kind",
        choices=("mixed", "crossing", "head_on", "overtaking", "group"),
        default="mixed",
        help="kind of random scenario to train on (default mixed)",
    )
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--out", type=output_folder, required=True, help="folder for the policy, logs and card")
    train.add_argument("--resume", action="store_true", help="continue the run in OUT from its latest checkpoint")
    train.add_argument("--people", type=positive_int, default=4, help="person slots of the observation")
    train.add_argument("--frames", type=positive_int, default=3, help="history frames per person")
    train.add_argument("--joints", type=_joints, default=None, help="comma-separated nav17 joints (default all)")
    train.add_argument("--rollout-steps", type=positive_int, default=1024, help="PPO: env steps per update")
    train.add_argument("--epochs", type=positive_int, default=5, help="PPO: passes over each rollout")
    train.add_argument("--learning-rate", type=positive_float, default=3e-4)
    train.add_argument("--eval-every", type=positive_int, default=10_000, help="env steps between evaluations")
    train.add_argument("--eval-episodes", type=positive_int, default=8, help="test-split scenarios per evaluation")
    train.add_argument("--checkpoint-every", type=positive_int, default=20_000, help="env steps between checkpoints")
    train.add_argument("--max-minutes", type=positive_float, default=None, help="stop and save after this wall time")
    train.set_defaults(func=_train)


def _command(config: Any, args: argparse.Namespace) -> str:
    """The ``uptor-sim train-planner`` command line of this run, every setting spelled out."""
    parts = ["uptor-sim", "train-planner"]
    for name, value in config.model_dump().items():
        if value is not None:
            text = ",".join(value) if isinstance(value, tuple) else str(value)
            parts += [f"--{name.replace('_', '-')}", text]
    return shlex.join([*parts, "--out", str(args.out), *(["--resume"] if args.resume else [])])


def _train(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from uptor_sim.errors import ScenarioError
    from uptor_sim.rl.train import TrainConfig, train_planner

    try:
        config = TrainConfig(**{name: getattr(args, name) for name in TrainConfig.model_fields})
        config.encoder()
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'joints'}: {e['msg']}" for e in exc.errors())
        raise ScenarioError(f"train-planner: {problems}") from None
    policy = train_planner(config, args.out, resume=args.resume, command=_command(config, args))
    print(f"wrote {policy}, {args.out / 'card.md'} and {args.out / 'learning_curve.png'}")
    return 0
