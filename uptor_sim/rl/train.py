"""``train_planner``: PPO or SAC on random ``HumanNav-v0`` scenarios behind the flat (optionally forecast) observation.

Training runs ``envs`` environments in worker processes (``SubprocVecEnv``; one torch thread everywhere),
on random scenarios of the train split. Every ``eval_every`` steps the deterministic policy drives the same
``eval_episodes`` random scenarios of the test split (people the policy never met), and a row goes to
``OUT/eval.csv``. Stable-Baselines3's own training log goes to ``OUT/logs/from-STEP/progress.csv`` (and
TensorBoard files where ``tensorboard`` is installed). Every ``checkpoint_every`` steps, and at the end, the
model is saved as a policy zip under ``OUT/checkpoints/`` (each loads as a planner); ``resume`` continues
from the latest one with the same settings. The end writes ``OUT/policy.zip``, ``OUT/learning_curve.png``
and ``OUT/card.md``. ``docs/planners.md`` has the commands and the measured results.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from uptor_sim.control.features import EncoderConfig
from uptor_sim.control.policy import ALGORITHMS, read_metadata, save_policy
from uptor_sim.errors import UptorSimError
from uptor_sim.forecast.train import git_commit

__all__ = ["NO_FORECAST", "TRAIN_HISTORY_LEN", "TrainConfig", "evaluate", "make_train_env", "train_planner"]

ORACLE_FORECASTS = ("oracle", "oracle_privileged")  # forecasts read from the env's info (its true future)
TRUE_FUTURE_S = 2.0  # the true future an oracle forecast reads, as far as HumanNavEnv gives it by default
NO_FORECAST = "none"  # --forecast none: the observation holds no forecast (the predictor `none` is zero_velocity)
TRAIN_HISTORY_LEN = 16  # one second of sensor history at 15 Hz, as the benchmark's episodes keep
TRAIN_MAX_PEOPLE = 5  # the most people a random scenario holds
EVAL_SEED = 10_000  # evaluation episode k is the test-split random scenario of seed EVAL_SEED + k
_OUTCOMES = ("goal", "collision", "wall", "timeout")
_SETTINGS_FILE = "train_config.json"


class TrainConfig(BaseModel):
    """Everything a training run depends on (``OUT/train_config.json``; ``resume`` checks it)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    algo: Literal["ppo", "sac"] = "ppo"
    timesteps: int = Field(200_000, ge=1, description="env steps over all envs")
    envs: int = Field(2, ge=1, description="environments, each in its own process when more than one")
    forecast: str = Field(NO_FORECAST, description="none, or a predictor spec whose forecast the policy observes")
    scenario_kind: str = Field("mixed", description="kind of random_scenario the envs draw")
    seed: int = Field(0, ge=0)
    people: int = Field(4, ge=1, description="person slots of the observation")
    frames: int = Field(3, ge=1, description="history frames per person in the observation")
    joints: tuple[str, ...] | None = Field(None, description="nav17 joints per frame; None for all 17")
    rollout_steps: int = Field(1024, ge=2, description="PPO: env steps over all envs per update")
    epochs: int = Field(5, ge=1, description="PPO: passes over each rollout")
    learning_rate: float = Field(3e-4, gt=0)
    eval_every: int = Field(10_000, ge=1, description="env steps between evaluations on the test split")
    eval_episodes: int = Field(8, ge=1, description="test-split random scenarios per evaluation")
    checkpoint_every: int = Field(20_000, ge=1, description="env steps between checkpoints")
    max_minutes: float | None = Field(None, gt=0, description="stop (and save) after this much wall time")

    def encoder(self) -> EncoderConfig:
        """The observation the policy is trained on."""
        forecast = None if self.forecast == NO_FORECAST else self.forecast
        return EncoderConfig(people=self.people, frames=self.frames, joints=self.joints, forecast=forecast)

    def settings(self) -> dict[str, Any]:
        """What a resumed run must share with the stored one (the budget may grow, the wall limit change)."""
        return self.model_dump(mode="json", exclude={"timesteps", "max_minutes"})


def make_train_env(config: TrainConfig, split: Literal["train", "test"] = "train") -> Any:
    """One random-scenario env of ``config``'s kind and split, behind the flat observation of its encoder.

    Its ``info`` carries the people's true future only for an oracle forecast, the one reader of it (the rest
    of training never looks: computing and pickling it would cost every step)."""
    from uptor_sim.envs.nav import HumanNavEnv
    from uptor_sim.envs.wrappers import EgocentricObservation

    needs_future = config.forecast in ORACLE_FORECASTS
    env = HumanNavEnv(
        scenario_kind=config.scenario_kind,
        split=split,
        max_people=TRAIN_MAX_PEOPLE,
        history_len=TRAIN_HISTORY_LEN,
        info_future_s=TRUE_FUTURE_S if needs_future else 0.0,
    )
    return EgocentricObservation(env, config=config.encoder())


def _worker_env(config: TrainConfig) -> Any:
    """A worker process's env (one torch thread: the workers share the cores with the learner)."""
    import torch

    torch.set_num_threads(1)
    return make_train_env(config)


def evaluate(model: Any, config: TrainConfig, episodes: int, env: Any | None = None) -> dict[str, float]:
    """Success, collision, wall and timeout rates, mean return and mean closest approach of the deterministic
    policy over the test-split random scenarios of seeds ``EVAL_SEED .. EVAL_SEED + episodes - 1``."""
    env = env or make_train_env(config, "test")
    outcomes, returns, clearances = [], [], []
    for k in range(episodes):
        observation, info = env.reset(seed=EVAL_SEED + k)
        total, nearest, done = 0.0, math.inf, False
        while not done:
            action, _ = model.predict(observation, deterministic=True)
            observation, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            nearest = min(nearest, float(info["min_clearance_m"]))
            done = terminated or truncated
        wall = bool(info["wall_contact"])
        human = bool(np.asarray(info["human_contact"]).any())
        outcomes.append("collision" if human else "wall" if wall else "goal" if info["goal_reached"] else "timeout")
        returns.append(total)
        clearances.append(nearest)
    rates = {f"{o}_rate": sum(x == o for x in outcomes) / episodes for o in _OUTCOMES}
    finite = [c for c in clearances if math.isfinite(c)]
    return {
        "episodes": episodes,
        **rates,
        "mean_return": float(np.mean(returns)),
        "mean_min_clearance_m": float(np.mean(finite)) if finite else math.nan,
    }


def _algorithm(algo: str) -> Any:
    try:
        import stable_baselines3
    except ImportError:
        raise UptorSimError("train-planner needs stable-baselines3: pip install 'uptor-sim[rl]'") from None
    return {"ppo": stable_baselines3.PPO, "sac": stable_baselines3.SAC}[algo]


def _new_model(config: TrainConfig, env: Any) -> Any:
    """A fresh PPO or SAC model with the settings documented in ``docs/planners.md``."""
    cls = _algorithm(config.algo)
    common = {"seed": config.seed, "device": "cpu", "verbose": 0}
    if config.algo == "ppo":
        steps = max(2, config.rollout_steps // config.envs)
        return cls(
            "MlpPolicy", env, n_steps=steps, batch_size=min(256, steps * config.envs), n_epochs=config.epochs,
            learning_rate=config.learning_rate, gamma=0.99, gae_lambda=0.95, ent_coef=0.005,
            policy_kwargs={"net_arch": [128, 128]}, **common,
        )  # fmt: skip
    return cls(
        "MlpPolicy", env, buffer_size=min(config.timesteps, 200_000), learning_starts=min(1000, config.timesteps // 4),
        batch_size=256, learning_rate=config.learning_rate, gamma=0.99, policy_kwargs={"net_arch": [128, 128]},
        **common,
    )  # fmt: skip


def _checkpoints(out: Path) -> list[tuple[int, Path]]:
    """The checkpoints under ``OUT/checkpoints``, by step."""
    found = []
    for path in (out / "checkpoints").glob("step-*.zip"):
        match = re.fullmatch(r"step-(\d+)\.zip", path.name)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found)


def _check_settings(out: Path, config: TrainConfig, resume: bool) -> None:
    """Write the run's settings, or on ``resume`` check them against the stored ones."""
    path = out / _SETTINGS_FILE
    if not resume:
        if path.exists():
            raise UptorSimError(f"{out}: holds a training run already; pass --resume to continue it or a new --out")
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(config.model_dump(mode="json"), indent=2) + "\n", encoding="utf-8")
        return
    if not path.exists():
        raise UptorSimError(f"{out}: --resume needs a training run there ({_SETTINGS_FILE} is missing)")
    stored = TrainConfig.model_validate(json.loads(path.read_text(encoding="utf-8")))
    changed = {k for k, v in config.settings().items() if stored.settings()[k] != v}
    if changed:
        raise UptorSimError(f"{out}: --resume with different settings ({', '.join(sorted(changed))}) than stored")
    path.write_text(json.dumps(config.model_dump(mode="json"), indent=2) + "\n", encoding="utf-8")


class _Run:
    """What the callback needs of one training run: its folder, config, clock and saved wall time."""

    def __init__(self, out: Path, config: TrainConfig, command: str, wall_before_s: float) -> None:
        self.out, self.config, self.command = out, config, command
        self.wall_before_s, self.start_s = wall_before_s, time.perf_counter()
        self.eval_env = make_train_env(config, "test")
        self.last_eval: dict[str, float] | None = None
        self.stopped_by_clock = False
        self.commit = git_commit()

    @property
    def wall_s(self) -> float:
        return self.wall_before_s + time.perf_counter() - self.start_s

    def metadata(self, model: Any) -> dict[str, Any]:
        return {
            "timesteps": int(model.num_timesteps),
            "wall_s": round(self.wall_s, 1),
            "seed": self.config.seed,
            "command": self.command,
            "commit": self.commit,
            "train_config": self.config.model_dump(mode="json"),
            "eval": self.last_eval,
        }

    def evaluate(self, model: Any) -> None:
        row = {"timesteps": int(model.num_timesteps), "wall_s": round(self.wall_s, 1)}
        self.last_eval = {**row, **evaluate(model, self.config, self.config.eval_episodes, self.eval_env)}
        path = self.out / "eval.csv"
        new = not path.exists()
        with path.open("a", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(self.last_eval))
            if new:
                writer.writeheader()
            writer.writerow(self.last_eval)

    def checkpoint(self, model: Any) -> Path:
        path = self.out / "checkpoints" / f"step-{model.num_timesteps}.zip"
        path.parent.mkdir(parents=True, exist_ok=True)
        return save_policy(model, path, self.config.algo, self.config.encoder(), self.metadata(model))


def _callback(run: _Run, total: int, progress: bool) -> Any:
    """The SB3 callback: progress bar, periodic evaluation and checkpoints, and the wall-clock limit."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    config = run.config

    class Callback(BaseCallback):
        def _on_training_start(self) -> None:
            done = self.model.num_timesteps
            self.bar = tqdm(total=total, initial=done, unit="step", disable=None if progress else True, leave=False)
            self.next_eval = (done // config.eval_every + 1) * config.eval_every
            self.next_checkpoint = (done // config.checkpoint_every + 1) * config.checkpoint_every

        def _on_step(self) -> bool:
            steps = self.model.num_timesteps
            self.bar.update(steps - self.bar.n)
            if steps >= self.next_eval:
                run.evaluate(self.model)
                self.next_eval += config.eval_every
                self.bar.set_postfix(success=run.last_eval["goal_rate"], collision=run.last_eval["collision_rate"])
            if steps >= self.next_checkpoint:
                run.checkpoint(self.model)
                self.next_checkpoint += config.checkpoint_every
            if config.max_minutes is not None and time.perf_counter() - run.start_s > 60.0 * config.max_minutes:
                run.stopped_by_clock = True
                return False
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Callback()


def _vec_env(config: TrainConfig) -> Any:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    factories: list[Callable[[], Any]] = [partial(_worker_env, config) for _ in range(config.envs)]
    env = SubprocVecEnv(factories) if config.envs > 1 else DummyVecEnv(factories)
    return VecMonitor(env)


def _logger(out: Path, start: int) -> Any:
    from stable_baselines3.common.logger import configure

    formats = ["csv"]
    with contextlib.suppress(ImportError):
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    return configure(str(out / "logs" / f"from-{start}"), formats)


def train_planner(
    config: TrainConfig, out: str | Path, *, resume: bool = False, progress: bool = True, command: str = ""
) -> Path:
    """Train as ``config`` says into ``out`` (see the module docstring); returns ``OUT/policy.zip``."""
    import torch

    if config.algo not in ALGORITHMS:  # pragma: no cover - pydantic refuses it first
        raise UptorSimError(f"algo: expected one of {ALGORITHMS}, found {config.algo!r}")
    out = Path(out)
    config.encoder()  # refuse unknown joints and bad forecast specs before any process starts
    if config.forecast != NO_FORECAST:
        from uptor_sim.control.planner import make_forecaster

        make_forecaster(config.forecast)
    _check_settings(out, config, resume)
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)
    env = _vec_env(config)
    try:
        found = _checkpoints(out) if resume else []
        if found:
            path = found[-1][1]
            model = _algorithm(config.algo).load(path, env=env, device="cpu")
            wall_before_s = float(read_metadata(path).get("wall_s", 0.0))
        else:
            model, wall_before_s = _new_model(config, env), 0.0
        run = _Run(out, config, command, wall_before_s)
        model.set_logger(_logger(out, int(model.num_timesteps)))
        remaining = config.timesteps - int(model.num_timesteps)
        if remaining > 0:
            model.learn(remaining, callback=_callback(run, config.timesteps, progress), reset_num_timesteps=not found)
        if run.last_eval is None or run.last_eval["timesteps"] != model.num_timesteps:
            run.evaluate(model)
        run.checkpoint(model)
        policy = save_policy(model, out / "policy.zip", config.algo, config.encoder(), run.metadata(model))
        from uptor_sim.rl.report import learning_curve, write_card

        learning_curve(out)
        write_card(out, read_metadata(policy), stopped_by_clock=run.stopped_by_clock)
    finally:
        env.close()
    return policy
