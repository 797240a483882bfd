"""Robot logs in CSV: read them, run the impact estimator over them, write the estimates.

    result = run_log("walk.csv", out="walk.impact.csv", plot="walk.png")

or ``quadimpact-estimate run walk.csv --out walk.impact.csv --plot walk.png``. Only numpy and
the csv module are needed (matplotlib only for the plot), so this runs on a real robot's logs.

Input log
---------

A CSV file with a header row (line 1) and one row per control tick. For each leg ``L`` in
FL, FR, HL, HR:

=============================  =====  ==========================================================
column                         unit   meaning
=============================  =====  ==========================================================
``time``                       s      sample time, strictly increasing (any origin)
``L_theta_hip``                rad    hip encoder angle (0 = thigh straight down, + swings the
                                      link backwards, see ``estimator.kinematics``)
``L_theta_knee``               rad    knee encoder angle, shank relative to thigh (> 0 bent)
``L_omega_hip``                rad/s  hip joint velocity
``L_omega_knee``               rad/s  knee joint velocity
``L_current_hip``              A      hip motor current measured by the driver (+ drives
                                      theta +); an empty cell (or ``nan``) is a missing sample
``L_current_knee``             A      knee motor current, likewise
=============================  =====  ==========================================================

Optional, for the ``body`` model (the moving body as an input, ``estimator.body``): the base
IMU's six columns ``imu_gyro_x``, ``imu_gyro_y``, ``imu_gyro_z`` (rad/s, body frame: x
forward, y left, z up) and ``imu_accel_x``, ``imu_accel_y``, ``imu_accel_z`` (m/s^2, the
accelerometer's specific force: +9.81 on z at rest). All six or none; every cell finite.
With them the default model is ``body``, without them ``extended``. The hip offsets from the
IMU come from the model's metadata (the robot it was trained on).

Columns may come in any order; other columns are ignored (e.g. ``L_true_normal_force`` in the
shipped simulator example ``estimator/data/example_log.csv``). Completely empty lines are
skipped. A missing current sample makes the estimator run the prediction only for that leg and
tick (``L_measurement_used`` = 0); every other cell must hold a finite number. Angles beyond
2 pi rad or velocities beyond 200 rad/s are refused as degrees / rpm / motor-side units.

Anything else raises ``LogFormatError`` (a ``ValueError``) naming the file, the line (1-based,
header = line 1) and the column: an empty file, a missing or duplicated required column, a
non-numeric or empty cell, a row with the wrong number of fields, a time that does not
increase, fewer than two data rows.

Sample time. The estimator runs at a fixed ``dt`` (the joint acceleration of the ``extended``
model is (omega[k] - omega[k-1]) / dt, and the filter's noise levels are per tick). ``dt`` is
the median of the time steps; if any step differs from it by more than 10 % (jitter, dropped
ticks) a ``LogTimingWarning`` is issued naming the worst line, and the run goes on with the
median. ``dt=`` (``--dt``) overrides the median. Log at the control rate the model was
calibrated for (the shipped models: 1 kHz); a subsampled log changes the per-tick noise.

Output
------

One row per input row: ``time``, then for each leg ``L`` (legs in the order FL, FR, HL, HR):

=====================================  ====  ======================================================
column                                 unit  meaning
=====================================  ====  ======================================================
``time``                               s     copied from the input
``L_detected``                         0/1   collision flag (any intensity > 0)
``L_force_x``, ``L_force_z``           N     foot contact force in the leg plane (x forward, z up),
                                             F = -J(q)^-T dT with the dead-banded torque gap dT
``L_force``                            N     its magnitude
``L_intensity_hip``, ``_knee``         N     the paper's eq. 10: T_diff / link length
``L_torque_predicted_hip``, ``_knee``  N*m   T_p, the ANN's no-load torque
``L_torque_filtered_hip``, ``_knee``   N*m   T_f, the UKF's filtered torque
``L_torque_measured_hip``, ``_knee``   N*m   T_m = torque per amp * current (empty if missing)
``L_measurement_used``                 0/1   0 where the tick ran the prediction only
=====================================  ====  ======================================================

The estimator is reset at the first row (``continuous`` mode: it filters through the whole
log). ``mode="swing"`` treats the log as one swing starting at row 0: each leg stops at its
first detection and reports that estimate to the end. Output files are written atomically:
on any error nothing (not even a partial file) is written.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Callable, Iterable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.body import leg_body_features
from estimator.fileio import atomic_path
from estimator.pipeline import MAX_ABS_ANGLE, MAX_ABS_VELOCITY, ImpactEstimator, Mode

LEG_NAMES: tuple[str, ...] = ("FL", "FR", "HL", "HR")
JOINTS: tuple[str, ...] = ("hip", "knee")
QUANTITIES: tuple[str, ...] = ("theta", "omega", "current")
REQUIRED_COLUMNS: tuple[str, ...] = ("time",) + tuple(
    f"{leg}_{qty}_{joint}" for leg in LEG_NAMES for qty in QUANTITIES for joint in JOINTS
)
IMU_COLUMNS: tuple[str, ...] = tuple(f"imu_{kind}_{axis}" for kind in ("gyro", "accel")
                                     for axis in "xyz")
OUTPUT_FIELDS: tuple[str, ...] = (
    "detected",
    "force_x",
    "force_z",
    "force",
    "intensity_hip",
    "intensity_knee",
    "torque_predicted_hip",
    "torque_predicted_knee",
    "torque_filtered_hip",
    "torque_filtered_knee",
    "torque_measured_hip",
    "torque_measured_knee",
    "measurement_used",
)
OUTPUT_COLUMNS: tuple[str, ...] = ("time",) + tuple(
    f"{leg}_{field}" for leg in LEG_NAMES for field in OUTPUT_FIELDS
)
DT_TOLERANCE = 0.10  # relative deviation of a time step from the median that is warned about
MISSING = {"", "nan"}  # current cells meaning "no sample" (case-insensitive, stripped)


class LogFormatError(ValueError):
    """A log that cannot be read; ``path``, ``line`` (1-based, header = 1) and ``column``."""

    def __init__(
        self, message: str, path: str | None = None, line: int | None = None,
        column: str | None = None,
    ) -> None:
        self.path, self.line, self.column, self.reason = path, line, column, message
        where = [str(path) if path is not None else "<log>"]
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {message}")


class LogTimingWarning(UserWarning):
    """The log's time steps are not uniform; the estimator uses one fixed dt."""


@dataclass(frozen=True)
class RobotLog:
    """A parsed log. ``time`` (n,) s; ``q`` rad, ``dq`` rad/s, ``current`` A (NaN = missing),
    each (n, 4, 2) = (row, leg ``LEG_NAMES``, [hip, knee]); ``dt`` the median time step, s;
    ``gyro`` (n, 3) rad/s and ``accel`` (n, 3) m/s^2 the IMU's readings, or None."""

    time: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    current: np.ndarray
    dt: float
    source: str = "<log>"
    gyro: np.ndarray | None = None
    accel: np.ndarray | None = None

    @property
    def n_rows(self) -> int:
        return int(self.time.shape[0])

    @property
    def missing(self) -> np.ndarray:
        """(n, 4) bool: rows and legs with at least one missing current sample."""
        return np.any(np.isnan(self.current), axis=-1)


def read_log(path: str | Path) -> RobotLog:
    """Read and check a CSV log (format in the module docstring); raises LogFormatError."""
    path = Path(path)
    # utf-8-sig: tolerate the byte-order mark spreadsheet programs put in front of the header.
    with open(path, newline="", encoding="utf-8-sig") as stream:
        return parse_log(stream, source=str(path))


def parse_log(lines: Iterable[str], source: str = "<log>") -> RobotLog:
    """Parse a log from an iterable of text lines (an open file); see ``read_log``."""
    reader = csv.reader(lines)
    try:
        header, index, rows, row_lines = _read_rows(reader, source)
    except csv.Error as err:
        raise LogFormatError(f"not a readable CSV file ({err})", source, reader.line_num) from None
    except UnicodeDecodeError:
        raise LogFormatError(
            "not a text (UTF-8) file", source, reader.line_num + 1
        ) from None
    if len(rows) < 2:
        raise LogFormatError(
            f"{'no data rows' if not rows else 'only one data row'}: need at least two rows "
            "to know the sample time", source, (row_lines[-1] + 1) if rows else 2, "time",
        )
    values, first_error = {}, None
    imu = [name for name in IMU_COLUMNS if name in index]
    if imu and len(imu) != len(IMU_COLUMNS):
        missing = [name for name in IMU_COLUMNS if name not in index]
        raise LogFormatError(f"IMU columns come all six or none: {missing} missing", source, 1,
                             missing[0])
    for name in REQUIRED_COLUMNS + tuple(imu):
        column, error = _parse_column(name, [row[index[name]] for row in rows])
        values[name] = column
        if error is not None:
            key = (error[0], index[name])
            if first_error is None or key < first_error[0]:
                first_error = (key, name, error[1])
    if first_error is not None:
        (row, _), name, message = first_error
        raise LogFormatError(message, source, row_lines[row], name)
    time = values["time"]
    steps = np.diff(time)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = bad[0] + 1
        raise LogFormatError(
            f"time {float(time[k])!r} s does not increase (previous row: "
            f"{float(time[k - 1])!r} s)",
            source, row_lines[k], "time",
        )
    for qty, limit, unit, hint in (
        ("theta", MAX_ABS_ANGLE, "rad", "degrees or encoder counts"),
        ("omega", MAX_ABS_VELOCITY, "rad/s", "rpm or motor-side speed"),
    ):
        for leg in LEG_NAMES:
            for joint in JOINTS:
                name = f"{leg}_{qty}_{joint}"
                over = np.flatnonzero(np.abs(values[name]) > limit)
                if over.size:
                    k = over[0]
                    raise LogFormatError(
                        f"{values[name][k]:g} is beyond {limit:g} {unit}: the column must be in "
                        f"{unit} ({hint} must be converted first)", source, row_lines[k], name,
                    )
    dt = float(np.median(steps))
    _warn_timing(steps, dt, row_lines, source)

    def stack(qty: str) -> np.ndarray:
        return np.stack(
            [np.stack([values[f"{leg}_{qty}_{j}"] for j in JOINTS], -1) for leg in LEG_NAMES], 1
        )

    gyro = accel = None
    if imu:
        gyro = np.stack([values[f"imu_gyro_{axis}"] for axis in "xyz"], -1)
        accel = np.stack([values[f"imu_accel_{axis}"] for axis in "xyz"], -1)
    return RobotLog(
        time=time, q=stack("theta"), dq=stack("omega"), current=stack("current"), dt=dt,
        source=source, gyro=gyro, accel=accel,
    )


def _read_rows(
    reader, source: str
) -> tuple[list[str], dict[str, int], list[list[str]], list[int]]:
    header = next(reader, None)
    if header is None:
        raise LogFormatError(
            f"empty file: expected a header row naming the columns {REQUIRED_COLUMNS[0]}, "
            f"{REQUIRED_COLUMNS[1]}, ... (see estimator.logs)", source, 1,
        )
    header = [name.strip() for name in header]
    index = _check_header(header, source)
    rows: list[list[str]] = []
    row_lines: list[int] = []
    for row in reader:
        if not row:  # a completely empty line
            continue
        if len(row) != len(header):
            if len(row) < len(header):
                column, what = header[len(row)], f"this row ends before column {len(row) + 1}"
            else:
                column, what = None, f"fields beyond the last column {header[-1]!r}"
            raise LogFormatError(
                f"{len(row)} fields, the header has {len(header)} ({what})",
                source, reader.line_num, column,
            )
        rows.append(row)
        row_lines.append(reader.line_num)
    return header, index, rows, row_lines


def _check_header(header: list[str], source: str) -> dict[str, int]:
    index: dict[str, int] = {}
    for i, name in enumerate(header):
        if name in REQUIRED_COLUMNS and name in index:
            raise LogFormatError(f"duplicate column {name!r}", source, 1, name)
        index.setdefault(name, i)
    missing = [name for name in REQUIRED_COLUMNS if name not in index]
    if missing:
        hint = ""
        if all(_is_number(cell) for cell in header if cell):
            hint = " (line 1 holds numbers: the header row is required)"
        shown = ", ".join(missing[:6])
        if len(missing) > 6:
            shown += f" and {len(missing) - 6} more"
        raise LogFormatError(f"missing required column(s) {shown}{hint}", source, 1, missing[0])
    return index


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _parse_column(name: str, cells: list[str]) -> tuple[np.ndarray, tuple[int, str] | None]:
    """Floats of one column and its first bad cell (row index, message), or None."""
    allow_missing = "_current_" in name
    try:
        if allow_missing:
            values = [np.nan if c.strip().lower() in MISSING else float(c) for c in cells]
        else:
            values = [float(c) for c in cells]
        column = np.array(values, dtype=float)
        bad = ~np.isfinite(column)
        if allow_missing:
            bad &= ~np.isnan(column)
        if not bad.any():
            return column, None
    except ValueError:
        pass
    for k, cell in enumerate(cells):  # the slow path, only for a bad file
        text = cell.strip()
        if allow_missing and text.lower() in MISSING:
            continue
        if not text:
            return np.empty(0), (k, "empty cell (only current columns may have missing samples)")
        try:
            number = float(text)
        except ValueError:
            return np.empty(0), (k, f"{cell!r} is not a number")
        if not np.isfinite(number):
            return np.empty(0), (k, f"{cell!r} is not a finite number")
    raise AssertionError("unreachable: a bad cell was detected but not found")


def _warn_timing(steps: np.ndarray, dt: float, row_lines: list[int], source: str) -> None:
    deviation = np.abs(steps - dt) / dt
    off = np.flatnonzero(deviation > DT_TOLERANCE)
    if off.size:
        k = off[np.argmax(deviation[off])]
        warnings.warn(
            f"{source}: {off.size} of {steps.size} time steps differ from the median "
            f"{dt * 1e3:.4g} ms by more than {DT_TOLERANCE:.0%} (worst: {steps[k] * 1e3:.4g} ms "
            f"before line {row_lines[k + 1]}); the estimator runs with the fixed median dt",
            LogTimingWarning,
            stacklevel=3,
        )


@dataclass(frozen=True)
class LogResult:
    """The estimates for every row; shapes (n, 4) or (n, 4, 2) = (row, leg, [hip, knee] or
    [x, z]). Units as in ``ImpactResult``."""

    time: np.ndarray
    dt: float
    detected: np.ndarray
    force: np.ndarray
    force_magnitude: np.ndarray
    intensity: np.ndarray
    predicted_torque: np.ndarray
    filtered_torque: np.ndarray
    measured_torque: np.ndarray
    measurement_used: np.ndarray
    source: str = "<log>"

    @property
    def n_rows(self) -> int:
        return int(self.time.shape[0])

    def columns(self) -> dict[str, np.ndarray]:
        """Output columns ``OUTPUT_COLUMNS`` -> (n,) arrays."""
        out: dict[str, np.ndarray] = {"time": self.time}
        for i, leg in enumerate(LEG_NAMES):
            fields = {
                "detected": self.detected[:, i].astype(int),
                "force_x": self.force[:, i, 0],
                "force_z": self.force[:, i, 1],
                "force": self.force_magnitude[:, i],
                "measurement_used": self.measurement_used[:, i].astype(int),
            }
            for j, joint in enumerate(JOINTS):
                fields[f"intensity_{joint}"] = self.intensity[:, i, j]
                fields[f"torque_predicted_{joint}"] = self.predicted_torque[:, i, j]
                fields[f"torque_filtered_{joint}"] = self.filtered_torque[:, i, j]
                fields[f"torque_measured_{joint}"] = self.measured_torque[:, i, j]
            out.update({f"{leg}_{field}": fields[field] for field in OUTPUT_FIELDS})
        return out

    def summary(self) -> str:
        """One line: rows, detections per leg, the largest force."""
        counts = self.detected.sum(axis=0)
        ticks = ", ".join(f"{leg} {n}" for leg, n in zip(LEG_NAMES, counts, strict=True))
        row, leg = np.unravel_index(np.argmax(self.force_magnitude), self.force_magnitude.shape)
        missing = int(np.sum(~self.measurement_used))
        text = (
            f"{self.source}: {self.n_rows} rows at {1.0 / self.dt:.4g} Hz; detected ticks "
            f"{ticks}; max force {self.force_magnitude[row, leg]:.1f} N "
            f"({LEG_NAMES[leg]} at t={self.time[row]:.6g} s)"
        )
        return text + (f"; {missing} leg-ticks without a current sample" if missing else "")


def estimate(log: RobotLog, estimator: ImpactEstimator) -> LogResult:
    """Run ``estimator`` (batch_shape (4,)) over every row, reset at the first row."""
    if estimator.batch_shape != (len(LEG_NAMES),):
        raise ValueError(
            f"the estimator must have batch_shape (4,) (legs {LEG_NAMES}), got "
            f"{estimator.batch_shape}"
        )
    rate = estimator.model.metadata.get("dataset", {}).get("control_rate_hz")
    if rate and abs(estimator.dt * rate - 1.0) > DT_TOLERANCE:
        warnings.warn(
            f"{log.source}: the estimator runs at dt={estimator.dt:g} s, but its model was "
            f"trained and calibrated at {rate:g} Hz: the per-tick noise levels, threshold and "
            "joint acceleration do not match (log at the control rate)",
            LogTimingWarning,
            stacklevel=2,
        )
    body = None
    if estimator.n_body:
        hips = estimator.model.metadata.get("hip_offsets")
        if log.gyro is None:
            raise LogFormatError(
                f"the {estimator.model.metadata.get('input_set', '')!r} model needs the IMU "
                f"columns {', '.join(IMU_COLUMNS)}; add them or use model='extended'",
                log.source, 1)
        if hips is None:
            raise ValueError("the model's metadata lacks 'hip_offsets' (m, body frame), needed "
                             "to turn the IMU's readings into per-leg features")
        body = leg_body_features(log.gyro, log.accel, np.asarray(hips), estimator.dt)
    n = log.n_rows
    legs, joints = (n, len(LEG_NAMES)), (n, len(LEG_NAMES), 2)
    out = {
        "detected": np.zeros(legs, bool), "force": np.zeros(joints),
        "force_magnitude": np.zeros(legs), "intensity": np.zeros(joints),
        "predicted_torque": np.zeros(joints), "filtered_torque": np.zeros(joints),
        "measured_torque": np.zeros(joints), "measurement_used": np.zeros(legs, bool),
    }
    estimator.reset(log.q[0], log.dq[0], body=None if body is None else body[0])
    for k in range(n):
        step = estimator.step(log.q[k], log.dq[k], log.current[k],
                              None if body is None else body[k])
        for name, array in out.items():
            array[k] = getattr(step, name)
    return LogResult(time=log.time, dt=estimator.dt, source=log.source, **out)


def write_outputs(
    result: LogResult, out: str | Path | None = None, plot: str | Path | None = None
) -> None:
    """Write the CSV (``out``) and the plot (``plot``); both or, on an error, neither."""
    with ExitStack() as stack:
        tmp_csv = stack.enter_context(atomic_path(Path(out), suffix=".csv")) if out else None
        if plot:
            plot = Path(plot)
            tmp_plot = stack.enter_context(atomic_path(plot, suffix=plot.suffix))
            _render_plot(result, tmp_plot, plot.suffix.lstrip(".") or "png", plot.name)
        if tmp_csv is not None:
            _write_csv(result, tmp_csv)


def _write_csv(result: LogResult, path: Path) -> None:
    columns = result.columns()
    cells = [np.array([repr(t) for t in result.time.tolist()])]
    for name in OUTPUT_COLUMNS[1:]:
        values = columns[name]
        if values.dtype.kind in "iub":
            cells.append(values.astype(int).astype(str))
        else:
            text = np.char.mod("%.6g", values + 0.0)  # + 0.0: no "-0"
            cells.append(np.where(np.isnan(values), "", text))
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(OUTPUT_COLUMNS)
        writer.writerows(zip(*cells, strict=True))


def _render_plot(result: LogResult, path: Path, fmt: str, name: str) -> None:
    """Per leg and joint: measured, predicted, filtered torque; |force| on a second axis."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise RuntimeError("--plot needs matplotlib: pip install matplotlib") from None
    fig = Figure(figsize=(13, 11), layout="constrained")
    canvas = FigureCanvasAgg(fig)
    if fmt not in canvas.get_supported_filetypes():
        raise ValueError(
            f"cannot plot to {name!r}: unknown format {fmt!r}; use e.g. .png, .pdf, .svg"
        )
    t = result.time - result.time[0]
    force_top = max(1.0, 1.1 * float(np.max(result.force_magnitude)))  # one scale for all legs
    axes = fig.subplots(len(LEG_NAMES), len(JOINTS), sharex=True, squeeze=False)
    for i, leg in enumerate(LEG_NAMES):
        for j, joint in enumerate(JOINTS):
            ax = axes[i, j]
            ax.plot(t, result.measured_torque[:, i, j], color="0.7", lw=0.6, label="measured T_m")
            ax.plot(t, result.predicted_torque[:, i, j], color="C0", lw=1.0, label="predicted T_p")
            ax.plot(t, result.filtered_torque[:, i, j], color="C1", lw=1.0, label="filtered T_f")
            ax.set_ylabel(f"{leg} {joint} torque (N·m)")
            force_ax = ax.twinx()
            force_ax.plot(t, result.force_magnitude[:, i], color="C3", lw=1.0, label="|F| est.")
            force_ax.fill_between(
                t, 0, 1, where=result.detected[:, i], color="C3", alpha=0.12, lw=0,
                transform=force_ax.get_xaxis_transform(), label="detected",
            )
            force_ax.set_ylabel("force (N)", color="C3")
            force_ax.set_ylim(0.0, force_top)
            if i == 0 and j == 0:
                handles = ax.get_legend_handles_labels()
                more = force_ax.get_legend_handles_labels()
                ax.legend(handles[0] + more[0], handles[1] + more[1], fontsize=7, loc="upper left")
    for ax in axes[-1]:
        ax.set_xlabel("time since the first row (s)")
    fig.suptitle(f"impact estimate: {Path(result.source).name}")
    fig.savefig(path, format=fmt, dpi=110)


EstimatorFactory = Callable[[float], ImpactEstimator]


def run_log(
    path: str | Path,
    out: str | Path | None = None,
    *,
    plot: str | Path | None = None,
    preset: str = "calibrated",
    model: str = "auto",
    mode: Mode = "continuous",
    dt: float | None = None,
    estimator_factory: EstimatorFactory | None = None,
) -> LogResult:
    """Read ``path``, run the estimator, write ``out`` (CSV) and ``plot`` if given.

    The estimator is ``estimator_factory(dt)`` or the shipped ``model`` with the ``preset``
    filter (``ImpactEstimator.from_pretrained``; ``auto``: ``body`` for a log with the IMU
    columns, else ``extended``); ``dt`` defaults to the log's median step.
    """
    log = read_log(path)
    if model == "auto":
        model = "body" if log.gyro is not None else "extended"
    if dt is None:
        dt = log.dt
    elif abs(dt - log.dt) > DT_TOLERANCE * log.dt:
        warnings.warn(
            f"{log.source}: dt={dt:g} s given, but the log's median time step is {log.dt:g} s",
            LogTimingWarning,
            stacklevel=2,
        )
    if estimator_factory is None:
        def estimator_factory(dt: float) -> ImpactEstimator:
            return ImpactEstimator.from_pretrained(
                preset=preset, model=model, batch_shape=(len(LEG_NAMES),), mode=mode, dt=dt
            )
    result = estimate(log, estimator_factory(dt))
    if out is not None or plot is not None:
        write_outputs(result, out, plot)
    return result
