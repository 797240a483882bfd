"""CSV robot logs: the shipped example end to end through the CLI, malformed files, gaps."""

from __future__ import annotations

import csv
import subprocess
import sys
import warnings
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from estimator.logs import (
    LEG_NAMES,
    OUTPUT_COLUMNS,
    REQUIRED_COLUMNS,
    LogFormatError,
    LogTimingWarning,
    read_log,
    run_log,
)

EXAMPLE = Path(str(resources.files("estimator") / "data" / "example_log.csv"))
OBSTACLE_LEG = "FL"  # estimator_lab.example_log puts the box under the front-left foot


def run_cli(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "estimator", *map(str, args)],
        capture_output=True, text=True, timeout=300,
    )


def read_table(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as stream:
        rows = list(csv.reader(stream))
    return rows[0], rows[1:]


def columns_of(path: Path) -> dict[str, np.ndarray]:
    """Numeric columns of a CSV file; empty cells become NaN."""
    header, rows = read_table(path)
    return {
        name: np.array([float(row[i]) if row[i] else np.nan for row in rows])
        for i, name in enumerate(header)
    }


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("cli")
    out, plot = out_dir / "impact.csv", out_dir / "impact.png"
    proc = run_cli("run", EXAMPLE, "--out", out, "--plot", plot)
    return proc, out, plot


def test_example_log_is_shipped_small_and_valid() -> None:
    assert EXAMPLE.is_file(), "generate it: quadimpact-example-log"
    assert EXAMPLE.stat().st_size < 1_000_000
    log = read_log(EXAMPLE)
    assert 500 <= log.n_rows <= 2000
    assert log.dt == pytest.approx(1e-3)
    header, _ = read_table(EXAMPLE)
    assert {f"{leg}_true_normal_force" for leg in LEG_NAMES} <= set(header)


def test_cli_runs_the_example_end_to_end(cli_run) -> None:
    proc, out, plot = cli_run
    assert proc.returncode == 0, proc.stderr
    summary = proc.stdout.strip().splitlines()
    assert len(summary) == 1 and "1000 rows" in summary[0] and "max force" in summary[0]
    assert plot.is_file() and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header, rows = read_table(out)
    assert tuple(header) == OUTPUT_COLUMNS
    assert len(rows) == read_log(EXAMPLE).n_rows
    data = columns_of(out)
    for leg in LEG_NAMES:
        for field in ("force_x", "force_z", "force", "intensity_hip", "intensity_knee",
                      "torque_predicted_hip", "torque_filtered_knee"):
            assert np.all(np.isfinite(data[f"{leg}_{field}"])), f"{leg}_{field}"
        assert set(np.unique(data[f"{leg}_detected"])) <= {0.0, 1.0}
        assert np.all(data[f"{leg}_measurement_used"] == 1)
    assert not list(out.parent.glob(".*")), "temporary files left behind"


def test_the_leg_that_hits_the_obstacle_is_detected(cli_run) -> None:
    """What docs/real-robot.md states of the shipped log (measured: PyBullet's contact on ticks
    247-457, flags on 248-458, 99.5 % of the contact ticks flagged, 32.4 N estimated against
    40.4 N true while pressing, no other leg flagged), held with a little room."""
    _, out, _ = cli_run
    truth, est = columns_of(EXAMPLE), columns_of(out)
    contact = truth[f"{OBSTACLE_LEG}_true_normal_force"] > 1.0
    detected = est[f"{OBSTACLE_LEG}_detected"] == 1
    assert contact.sum() > 150, "the example log should hold a real contact"
    assert (detected & contact).sum() >= 0.95 * contact.sum()
    assert (detected & ~contact).sum() <= 2  # the one-tick lag at the end, at most
    onset, first = np.flatnonzero(contact)[0], np.flatnonzero(detected)[0]
    # The current at tick k reflects the contact from tick k - 1: one control period late.
    assert 1 <= first - onset <= 2, f"flagged {first - onset} ticks after the impact"
    pressing = contact & detected
    ratio = est[f"{OBSTACLE_LEG}_force"][pressing].mean() / \
        truth[f"{OBSTACLE_LEG}_true_normal_force"][pressing].mean()
    assert 0.7 <= ratio <= 1.1, f"estimated / true force while pressing: {ratio:.2f}"
    for leg in LEG_NAMES:  # the other feet touch nothing and are never flagged
        if leg != OBSTACLE_LEG:
            assert truth[f"{leg}_true_normal_force"].max() == 0.0
            assert not est[f"{leg}_detected"].any(), leg


# --- malformed logs -----------------------------------------------------------------------


def example_lines(n_rows: int = 40) -> list[str]:
    return EXAMPLE.read_text().splitlines()[: n_rows + 1]


def write_lines(path: Path, lines: list[str]) -> Path:
    path.write_text("".join(line + "\n" for line in lines))
    return path


def set_cell(lines: list[str], line_no: int, column: str, value: str) -> list[str]:
    """Copy of ``lines`` with the cell (1-based line, column name) replaced."""
    lines = list(lines)
    header = lines[0].split(",")
    cells = lines[line_no - 1].split(",")
    cells[header.index(column)] = value
    lines[line_no - 1] = ",".join(cells)
    return lines


def drop_column(lines: list[str], column: str) -> list[str]:
    i = lines[0].split(",").index(column)
    return [",".join(c for k, c in enumerate(line.split(",")) if k != i) for line in lines]


def swap_rows(lines: list[str], a: int, b: int) -> list[str]:
    lines = list(lines)
    lines[a - 1], lines[b - 1] = lines[b - 1], lines[a - 1]
    return lines


def ragged(lines: list[str], line_no: int) -> list[str]:
    lines = list(lines)
    lines[line_no - 1] = ",".join(lines[line_no - 1].split(",")[:-3])
    return lines


MALFORMED = {
    "missing column": (lambda ls: drop_column(ls, "HL_omega_knee"), 1, "HL_omega_knee",
                       "missing"),
    "non-numeric": (lambda ls: set_cell(ls, 7, "FR_theta_knee", "1.2x"), 7, "FR_theta_knee",
                    "not a number"),
    "empty angle cell": (lambda ls: set_cell(ls, 12, "HR_omega_hip", ""), 12, "HR_omega_hip",
                         "empty cell"),
    "non-finite current": (lambda ls: set_cell(ls, 9, "FL_current_knee", "inf"), 9,
                           "FL_current_knee", "finite"),
    "unsorted time": (lambda ls: swap_rows(ls, 10, 11), 11, "time", "does not increase"),
    "repeated time": (lambda ls: set_cell(ls, 6, "time", ls[4].split(",")[0]), 6, "time",
                      "does not increase"),
    "ragged row": (lambda ls: ragged(ls, 15), 15, None, "fields"),
    "degrees": (lambda ls: set_cell(ls, 4, "HL_theta_hip", "45"), 4, "HL_theta_hip", "rad"),
    "empty file": (lambda ls: [], 1, None, "empty file"),
    "header only": (lambda ls: ls[:1], 2, "time", "no data rows"),
    "no header": (lambda ls: ls[1:], 1, "time", "header row is required"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_log_names_line_and_column(case: str, tmp_path) -> None:
    edit, line, column, text = MALFORMED[case]
    path = write_lines(tmp_path / "bad.csv", edit(example_lines()))
    with pytest.raises(LogFormatError) as info:
        read_log(path)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.line == line
    assert f"line {line}" in str(err) and text in str(err) and str(path) in str(err)
    if case == "ragged row":  # the row is short: the first absent column is named
        header = example_lines()[0].split(",")
        column = header[len(header) - 3]
    assert err.column == column
    if column is not None:
        assert repr(column) in str(err)


def test_the_earliest_bad_cell_is_reported(tmp_path) -> None:
    lines = set_cell(example_lines(), 20, "FL_theta_hip", "a")
    lines = set_cell(lines, 8, "HR_current_knee", "b")
    with pytest.raises(LogFormatError) as info:
        read_log(write_lines(tmp_path / "bad.csv", lines))
    assert (info.value.line, info.value.column) == (8, "HR_current_knee")


@pytest.mark.parametrize("case", ["non-numeric", "missing column", "empty file", "ragged row"])
def test_cli_exits_2_on_a_malformed_log_and_writes_nothing(case: str, tmp_path) -> None:
    edit, line, _, _ = MALFORMED[case]
    path = write_lines(tmp_path / "bad.csv", edit(example_lines()))
    out, plot = tmp_path / "out" / "impact.csv", tmp_path / "out" / "impact.png"
    proc = run_cli("run", path, "--out", out, "--plot", plot)
    assert proc.returncode == 2
    assert f"line {line}" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stdout == ""
    assert not out.exists() and not plot.exists()
    assert not out.parent.exists() or not list(out.parent.iterdir())


def test_cli_exits_2_on_a_missing_log(tmp_path) -> None:
    proc = run_cli("run", tmp_path / "absent.csv", "--out", tmp_path / "o.csv")
    assert proc.returncode == 2 and "absent.csv" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "o.csv").exists()


def test_an_existing_output_survives_a_failed_run(tmp_path) -> None:
    out = tmp_path / "impact.csv"
    out.write_text("previous result\n")
    path = write_lines(tmp_path / "bad.csv", MALFORMED["non-numeric"][0](example_lines()))
    assert run_cli("run", path, "--out", out).returncode == 2
    assert out.read_text() == "previous result\n"


# --- tolerated irregularities -------------------------------------------------------------


def test_missing_current_cells_run_prediction_only(tmp_path) -> None:
    lines = example_lines(300)
    gap = range(100, 131)  # data rows (line = row + 2)
    for row in gap:
        lines = set_cell(lines, row + 2, f"{OBSTACLE_LEG}_current_hip", "")
    lines = set_cell(lines, 250 + 2, "HR_current_knee", "NaN")
    path = write_lines(tmp_path / "gappy.csv", lines)
    log = read_log(path)
    assert log.missing.sum() == len(gap) + 1
    out = tmp_path / "impact.csv"
    result = run_log(path, out)
    fl, hr = LEG_NAMES.index(OBSTACLE_LEG), LEG_NAMES.index("HR")
    used = result.measurement_used
    assert not used[list(gap), fl].any() and used[99, fl] and used[131, fl]
    assert not used[250, hr] and used[:, [1, 2]].all()
    assert used.sum() == used.size - len(gap) - 1
    for field in ("force", "force_magnitude", "intensity", "predicted_torque",
                  "filtered_torque"):
        assert np.all(np.isfinite(getattr(result, field))), field
    data = columns_of(out)
    assert np.all(data[f"{OBSTACLE_LEG}_measurement_used"][list(gap)] == 0)
    assert np.isnan(data[f"{OBSTACLE_LEG}_torque_measured_hip"][list(gap)]).all()
    # per joint: the knee's good readings in those ticks are still used
    knee = data[f"{OBSTACLE_LEG}_torque_measured_knee"]
    assert np.isfinite(knee).all()
    assert np.isfinite(data[f"{OBSTACLE_LEG}_force"]).all()


def test_column_order_is_free_and_extra_columns_are_ignored(tmp_path) -> None:
    header, rows = read_table(EXAMPLE)
    order = list(reversed(range(len(header))))
    path = tmp_path / "shuffled.csv"
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow([header[i] for i in order] + ["note"])
        writer.writerows([row[i] for i in order] + ["x"] for row in rows[:50])
    a, b = read_log(path), read_log(EXAMPLE)
    np.testing.assert_array_equal(a.q, b.q[:50])
    np.testing.assert_array_equal(a.current, b.current[:50])
    assert set(REQUIRED_COLUMNS) <= set(header)


def test_non_uniform_sample_time_warns_and_uses_the_median(tmp_path) -> None:
    lines = set_cell(example_lines(), 21, "time", "0.0195")  # a 0.5 ms step, then 1.5 ms
    path = write_lines(tmp_path / "jitter.csv", lines)
    with pytest.warns(LogTimingWarning, match="line 21"):
        log = read_log(path)
    assert log.dt == pytest.approx(1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_log(EXAMPLE)  # the example is uniform: no warning


def test_estimator_modules_need_neither_the_simulator_nor_matplotlib() -> None:
    code = (
        "import sys, estimator.logs, estimator.__main__; "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('pybullet', 'quadenv', "
        "'matplotlib', 'torch')]; print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
