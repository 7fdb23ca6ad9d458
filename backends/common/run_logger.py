"""Metrics logging shared by all backends: ``run_dir/metrics.csv`` + TensorBoard (+ W&B).

``metrics.csv`` is always written (the harness's plots read it): one row per :meth:`RunLogger.log`
call, column ``step`` first and then every metric name in the order it first appeared. When a
call brings a new name the file is rewritten with the wider header (atomically), so the file
always has one consistent header; cells of metrics a row did not log are empty.

TensorBoard and Weights & Biases go through :mod:`torchrl.record.loggers` (event files in
``run_dir/tensorboard``; W&B files in ``run_dir/wandb``, offline unless ``WANDB_MODE=online``,
project ``$WANDB_PROJECT`` or ``dreamsmooth``).

Videos (:meth:`RunLogger.log_video`, the evaluation videos of :mod:`.video`): an animated GIF in
``run_dir/videos/<name>_step<step>.gif`` always, as an image summary in TensorBoard (its Images
tab plays it; no moviepy needed) and as a ``wandb.Video`` of that file in W&B.

Resuming: ``RunLogger(run_dir, resume=True, resume_step=N)`` keeps the existing rows with
``step <= N`` (``N`` = the env step of the checkpoint being resumed), drops the rest (they were
logged after the checkpoint and will be logged again), and appends. TensorBoard events with
step > N are purged the same way.

Damage: :func:`read_metrics` reads a ``metrics.csv`` and stops at its first damaged row (NUL
bytes, a wrong number of fields, a value that is not a number, a last row cut before its end of
line). On resume the rows before it are kept and the original file is moved aside whole to
``metrics.csv.damaged-<time>`` with a :class:`MetricsFileWarning` naming both files. A new run
(``resume=False``) over an existing ``metrics.csv`` with rows moves that file aside to
``metrics.csv.earlier-<time>`` instead of replacing it. Nothing is deleted.

Metric names: :mod:`dreamsmooth.backends.common.metrics` (``step`` = agent steps).
"""

from __future__ import annotations

import csv
import math
import os
import pathlib
import time
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from . import progress

EVAL_RETURN = "eval/return"
EVAL_SCORE = "eval/score"

_KNOWN_BACKENDS = ("csv", "tensorboard", "wandb")


def _parse_backends(backends: str | Iterable[str] | None) -> list[str]:
    if backends is None:
        names: list[str] = []
    elif isinstance(backends, str):
        names = [b.strip() for b in backends.split(",") if b.strip()]
    else:
        names = [str(b).strip() for b in backends]
    unknown = [b for b in names if b not in _KNOWN_BACKENDS]
    if unknown:
        raise ValueError(f"logger: unknown backend(s) {unknown}; allowed values: {list(_KNOWN_BACKENDS)}")
    out = ["csv"]
    out += [b for b in names if b != "csv" and b not in out]
    return out


class MetricsFileWarning(UserWarning):
    """A damaged or earlier ``metrics.csv`` was moved aside; the message names both files."""


@dataclass
class MetricsFile:
    """What :func:`read_metrics` found: the header, the intact rows (name -> text of non-empty
    cells) and, if the file is damaged, why (naming the file and the line)."""

    columns: list[str]
    rows: list[dict[str, str]]
    problem: str | None = None


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_metrics(path) -> MetricsFile:
    """Read a ``metrics.csv`` up to its first damaged line (module docstring): every row must have
    the header's number of fields, a numeric ``step`` and numbers (or nothing) in every other cell,
    and end with a newline; the header must start with ``step``."""
    path = pathlib.Path(path)
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    columns: list[str] = ["step"]
    rows: list[dict[str, str]] = []

    def damaged(number: int, why: str) -> MetricsFile:
        return MetricsFile(columns, rows, f"{path} line {number} is damaged ({why})")

    if not lines:
        return MetricsFile(columns, rows, None if not tail else f"{path} line 1 is damaged (the header is cut)")
    for number, raw in enumerate(lines, start=1):
        if b"\x00" in raw:
            return damaged(number, "NUL bytes")
        try:
            text = raw.decode("utf-8").rstrip("\r")
        except UnicodeDecodeError:
            return damaged(number, "not UTF-8 text")
        try:
            fields = next(csv.reader([text]), [])
        except csv.Error as e:
            return damaged(number, str(e))
        if number == 1:
            if not fields or fields[0] != "step":
                return damaged(number, f"the header does not start with 'step': {text[:80]!r}")
            columns = fields
            continue
        if len(fields) != len(columns):
            return damaged(number, f"{len(fields)} fields, the header has {len(columns)}")
        bad = next((c for c, v in zip(columns, fields) if v and not _number(v)), None)
        if bad is not None or not fields[0]:
            return damaged(number, f"column {bad or 'step'!r} is not a number")
        rows.append({c: v for c, v in zip(columns, fields) if v})
    if tail:
        return damaged(len(lines) + 1, "the last row is cut before its end of line")
    return MetricsFile(columns, rows, None)


def _holds_rows(path: pathlib.Path) -> bool:
    found = read_metrics(path)
    return bool(found.rows) or found.problem is not None


def _move_aside(path: pathlib.Path, tag: str) -> pathlib.Path:
    target = path.with_name(f"{path.name}.{tag}-{time.strftime('%Y%m%d-%H%M%S')}")
    n = 1
    while target.exists():
        target, n = path.with_name(f"{path.name}.{tag}-{time.strftime('%Y%m%d-%H%M%S')}-{n}"), n + 1
    os.replace(path, target)
    return target


def _to_float(value) -> float:
    if hasattr(value, "item"):
        value = value.item()
    return float(value)


def _format(value: float) -> str:
    return repr(float(value))


class RunLogger:
    """Log scalar metrics of one run.

    Args:
        run_dir: the run directory (created if needed).
        backends: ``"csv"``, ``"tensorboard"``, ``"wandb"``, a comma-separated string of them or a
            sequence; ``csv`` is always included. ``cfg.logger`` can be passed as is.
        resume: keep the existing ``metrics.csv`` and append to it (otherwise it is replaced).
        resume_step: with ``resume``, drop existing rows whose step is larger than this.
        wandb_kwargs: extra keyword arguments for :class:`torchrl.record.loggers.WandbLogger`
            (``project``, ``offline``, ``config``, ...).
    """

    def __init__(
        self,
        run_dir: str | os.PathLike,
        backends: str | Iterable[str] | None = ("csv", "tensorboard"),
        resume: bool = False,
        resume_step: int | None = None,
        wandb_kwargs: Mapping | None = None,
    ) -> None:
        self.run_dir = pathlib.Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.backends = _parse_backends(backends)
        self.csv_path = self.run_dir / "metrics.csv"
        self._columns: list[str] = ["step"]
        self._rows: list[dict[str, str]] = []
        if resume and self.csv_path.exists():
            found = read_metrics(self.csv_path)
            self._columns = found.columns
            self._rows = [r for r in found.rows if resume_step is None or float(r["step"]) <= resume_step]
            if found.problem is not None:
                aside = _move_aside(self.csv_path, "damaged")
                warnings.warn(f"{found.problem}: kept its {len(found.rows)} intact rows before that line in "
                              f"{self.csv_path}; the whole original file is {aside}", MetricsFileWarning, stacklevel=2)
        elif self.csv_path.exists() and _holds_rows(self.csv_path):
            aside = _move_aside(self.csv_path, "earlier")
            warnings.warn(f"{self.csv_path} held rows of an earlier run; a new run starts here, so that file is now "
                          f"{aside}", MetricsFileWarning, stacklevel=2)
        self._rewrite()
        self._loggers = []
        if "tensorboard" in self.backends:
            self._loggers.append(_tensorboard_logger(self.run_dir, resume_step if resume else None))
        if "wandb" in self.backends:
            from torchrl.record.loggers import WandbLogger

            kwargs = {
                "offline": os.environ.get("WANDB_MODE", "offline") != "online",
                "project": os.environ.get("WANDB_PROJECT", "dreamsmooth"),
                **(wandb_kwargs or {}),
            }
            save_dir = self.run_dir / "wandb"
            save_dir.mkdir(exist_ok=True)
            self._loggers.append(WandbLogger(exp_name=self.run_dir.name, save_dir=str(save_dir), **kwargs))
        self.closed = False

    @property
    def rows(self) -> list[dict[str, float]]:
        """The rows logged so far (including kept rows from before a resume), as floats."""
        return [{k: float(v) for k, v in r.items()} for r in self._rows]

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        """Log ``metrics`` (name -> scalar; tensors with one element are fine) at env step ``step``."""
        if self.closed:
            raise RuntimeError("RunLogger.log() after close()")
        values = {str(k): _to_float(v) for k, v in metrics.items()}
        if "step" in values:
            raise ValueError("metric name 'step' is reserved for the step column")
        row = {"step": str(int(step))}
        row.update({k: _format(v) for k, v in values.items()})
        self._rows.append(row)
        new = [k for k in values if k not in self._columns]
        if new:
            self._columns += new
            self._rewrite()
        else:
            with open(self.csv_path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=self._columns).writerow(row)
        finite = {k: v for k, v in values.items() if math.isfinite(v)}
        for logger in self._loggers:
            if _is_wandb(logger):  # one W&B history row per call, not one per metric
                _wandb_log(logger, finite, int(step))
            else:
                for k, v in finite.items():
                    logger.log_scalar(k, v, step=int(step))
        progress.report(int(step), values)

    def log_video(self, step: int, name: str, frames, fps: int | None = None) -> pathlib.Path:
        """Log a video ``name`` (e.g. ``eval/video``) at env step ``step``: ``frames`` uint8
        ``[T, H, W, 3]`` or ``[T, 3, H, W]``, played at ``fps`` (default :data:`.video.FPS`) frames
        per second. Returns the GIF written under ``run_dir/videos``."""
        from . import video

        if self.closed:
            raise RuntimeError("RunLogger.log_video() after close()")
        frames = video.to_hwc(frames)
        gif = video.encode_gif(frames, fps or video.FPS)
        path = self.run_dir / "videos" / f"{name.replace('/', '_')}_step{int(step):09d}.gif"
        path.parent.mkdir(exist_ok=True)
        tmp = path.with_name(path.stem + ".tmp.gif")
        tmp.write_bytes(gif)
        os.replace(tmp, path)
        for logger in self._loggers:
            if _is_wandb(logger):
                import wandb

                _wandb_log(logger, {name: wandb.Video(str(path), format="gif")}, int(step))
            else:
                _tensorboard_gif(logger.experiment, name, gif, frames.shape[1], frames.shape[2], int(step))
        return path

    def _rewrite(self) -> None:
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self._columns)
            writer.writeheader()
            writer.writerows(self._rows)
        os.replace(tmp, self.csv_path)

    def close(self) -> None:
        """Flush and close every backend (idempotent)."""
        if self.closed:
            return
        self.closed = True
        for logger in self._loggers:
            experiment = getattr(logger, "experiment", None)
            if hasattr(experiment, "close"):
                experiment.close()
            elif hasattr(experiment, "finish"):
                experiment.finish()

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _is_wandb(logger) -> bool:
    from torchrl.record.loggers import WandbLogger

    return isinstance(logger, WandbLogger)


def _wandb_log(logger, payload: Mapping, step: int) -> None:
    """Log ``payload`` as one W&B row the way torchrl's ``WandbLogger.log_scalar`` logs one value:
    each metric ``<group>/<name>`` gets the step in ``<group>/step`` (``step`` for names without a
    group), its x-axis in W&B (``define_metric``); W&B's own row counter ``_step`` stays internal."""
    if not payload:
        return
    log_payload = getattr(logger, "_log_payload", None)
    if log_payload is not None:  # torchrl >= 0.15: per-group step keys, defined once
        log_payload(dict(payload), step=step)
    else:
        logger.experiment.log({**payload, "step": step})


def _tensorboard_gif(writer, tag: str, gif: bytes, height: int, width: int, step: int) -> None:
    """Write an encoded GIF as a TensorBoard image summary (what ``SummaryWriter.add_video`` writes,
    without its moviepy dependency)."""
    from tensorboard.compat.proto.summary_pb2 import Summary

    image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=gif)
    writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
    writer.flush()


def _tensorboard_logger(run_dir: pathlib.Path, purge_after: int | None):
    from torchrl.record.loggers import TensorboardLogger

    class _ResumableTensorboardLogger(TensorboardLogger):
        # torchrl's logger creates a SummaryWriter without purge_step; on resume we purge the
        # events logged after the checkpoint so curves do not fold back on themselves.
        def _create_experiment(self):
            from torch.utils.tensorboard import SummaryWriter

            purge = None if purge_after is None else int(purge_after) + 1
            return SummaryWriter(log_dir=os.path.join(self.log_dir, self.exp_name), purge_step=purge)

    return _ResumableTensorboardLogger(exp_name="tensorboard", log_dir=str(run_dir))
