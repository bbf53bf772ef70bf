"""The measured tables of the docs, generated from the records in bench/records/.

    .venv/bin/python -m bench.report            # rewrite the generated blocks in place
    .venv/bin/python -m bench.report --check    # exit 1 if a generated block is stale

A generated block sits between two markers in a markdown file (README.md, docs/performance.md):

    <!-- BEGIN GENERATED status (python -m bench.report) -->
    ...
    <!-- END GENERATED status -->

and nothing else of the file is touched. Blocks: ``status`` (the goals and their latest
measurement, README.md) and one per bench name (``bench_solver``, ``make_test``, ...: every record
of that bench, newest first, docs/performance.md). A figure is never typed into those tables:
add a record (bench/record.py; the bench scripts write one per run) and run this command.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.record import RECORDS, ROOT, SCHEMA, SCHEMA_VERSION, read_records  # noqa: E402
from tribogen import formats  # noqa: E402

FILES = ("README.md", "docs/performance.md", "docs/stability.md")
BLOCK = re.compile(r"(<!-- BEGIN GENERATED (?P<name>[\w.-]+) \(python -m bench\.report\) -->\n)"
                   r"(?P<body>.*?)"
                   r"(<!-- END GENERATED (?P=name) -->)", re.S)
REQUIRED = ("schema", "schema_version", "bench", "command", "commit", "date", "load", "figures",
            "baseline")

# columns of each bench's table: (key, title); "baseline:KEY" reads the baseline row of the same
# case; figures not listed are shown in the last column, so no transcribed number is hidden
COLUMNS = {
    "make_test": [("tests", "tests"), ("test_seconds", "tests s"), ("with_setup_seconds", "with set-up s")],
    "make_demo": [("total_seconds", "total s"), ("nscd_seconds", "NSCD s"), ("yade_seconds", "YADE s"),
                  ("friction_nscd", "friction NSCD"), ("friction_yade", "friction YADE")],
    "bench_tribogen": [("bodies", "bodies"), ("seconds", "wall s"), ("cpu_seconds", "CPU s"),
                       ("backend", "backend"), ("baseline:scipy_voronoi_seconds", "scipy Voronoi s")],
    "bench_cleaning": [("corners_under_min_angle", "corners < min_angle"), ("corners", "corners"),
                       ("worst_overlap_percent", "worst overlap %"), ("generate_seconds", "generate s"),
                       ("baseline:corners_under_min_angle", "unshaved: corners < min_angle"),
                       ("baseline:worst_overlap_percent", "unshaved: worst overlap %")],
    "bench_solver": [("nscd", "--nscd"), ("ms_per_step", "ms/step"), ("cpu_ms_per_step", "CPU ms/step"),
                     ("sweeps_per_step", "sweeps/step"), ("nlgs_ms", "NLGS ms"),
                     ("detection_ms", "detection ms"), ("m_updates_per_s", "M updates/s"),
                     ("baseline:detection_speedup", "detection x all pairs")],
    "bench_nlgs": [("contacts", "contacts"), ("solver", "solver"), ("tolerance", "tol"),
                   ("sweeps", "sweeps"), ("seconds", "s"), ("x_siconos", "x Siconos")],
    "bench_drift": [("path", "path"), ("tolerance", "tol"), ("median_sweeps", "median sweeps"),
                    ("median_seconds", "median s"), ("baseline:median_sweeps", "without: median sweeps"),
                    ("baseline:median_seconds", "without: median s")],
    "bench_yade": [("bodies", "bodies"), ("threads", "-j"), ("steps_per_s", "steps/s"), ("wall_vs_j1", "steps/s vs -j1"),
                   ("cpu_us_per_pair_step", "CPU us/pair/step"), ("cpu_vs_yade", "CPU vs YADE's law"),
                   ("baseline:steps_per_s", "YADE's law steps/s")],
    "bench_stability": [("engine", "engine"), ("status", "status"), ("penetration_growth", "pen. growth / d"),
                        ("nlgs_iterations_mean", "sweeps/step"), ("unconverged_steps", "unconverged"),
                        ("wall_s", "wall s")],
    "bench_cohesive_column": [("variant", "variant"), ("threads", "threads"), ("sweeps", "sweeps"), ("error", "error"),
                              ("capped", "at the cap"), ("seconds", "s"), ("baseline:sweeps", "default: sweeps"),
                              ("baseline:error", "default: error"), ("baseline:seconds", "default: s")],
    "bench_impacts": [("variant", "variant"), ("status", "status"),
                      ("penetration_growth", "pen. growth / d"), ("nlgs_iterations_mean", "sweeps/step"),
                      ("unconverged_steps", "unconverged"), ("wall_s", "wall s"),
                      ("baseline:status", "baseline status"),
                      ("baseline:penetration_growth", "baseline pen. growth / d")],
    "solver_run": [("unconverged_steps", "unconverged"), ("friction", "friction"),
                   ("wall_seconds", "wall s")],
    "comparisons_study": [("engine", "engine"), ("cpu_seconds", "CPU s"), ("friction", "friction"),
                          ("setting", "setting")],
    "comparisons_trends": [("steady_friction", "steady friction at mu 0.1 / 0.3 / 0.5"), ("slope", "slope")],
    "yade_stiffness": [("steps", "steps"), ("overlap_max_percent", "largest overlap %"), ("friction", "friction"),
                       ("friction_std", "std")],
}

# the README's status table: a goal, where its figure is read, the target
GOALS = [
    ("tribogen: the Fig. 10 sample (27,388 grains) in at most 10 s on 2 cores", "bench_tribogen",
     {"case": "fig10"}, "seconds", "s", lambda v: v <= 10),
    ("solver: >= 20 M contact updates/s, ~2,000 grains, one core, plain sweeps", "bench_solver",
     {"case": "large sample", "acceleration": "plain"}, "m_updates_per_s", "M/s", lambda v: v >= 20),
    ("solver: matrix-free NLGS >= 10x Siconos NSGS at 1e-4, sheared 2,000 grains", "bench_nlgs",
     {"case": "shear test, 2,000 grains", "solver": "matrix-free", "tolerance": 1e-4}, "x_siconos", "x",
     lambda v: v >= 10),
    ("solver: the same on the 24x24x6 cube pile at 1e-6 (Siconos uncapped)", "bench_nlgs",
     {"case": "cube pile 24x24x6", "solver": "matrix-free", "tolerance": 1e-6, "seed": 0}, "x_siconos", "x",
     lambda v: v >= 10),
    ("solver: the same on FCLIB's Box_Stacks at 1e-6", "bench_nlgs",
     {"case": "Box_Stacks", "solver": "matrix-free", "tolerance": 1e-6}, "x_siconos", "x", lambda v: v >= 10),
    ("solver: assembled path >= Siconos on FCLIB's one-contact CubeH8 at 1e-4", "bench_nlgs",
     {"case": "CubeH8", "solver": "assembled", "tolerance": 1e-4}, "x_siconos", "x", lambda v: v >= 1),
    ("comparisons: `make demo` ends with \"agree\" in at most 5 min after set-up, fresh clone (issue 26)", "make_demo",
     {"case": "agreement scene, tiny sample", "verdict": "agree"}, "total_seconds", "s", lambda v: v <= 300),
    ("comparisons: `make demo` on the default sample (the surrogate; no goal)", "make_demo",
     {"case": "default sample"}, "total_seconds", "s", None),
]


def fmt(value):
    """A figure as the tables print it: 4 significant digits, ints as ints, null as '-'."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}" if abs(value) >= 10000 else str(value)
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value == 0:
            return "0"
        if abs(value) < 1e-3 or abs(value) >= 1e6:
            return f"{value:.3g}"
        return f"{value:.4g}"
    if isinstance(value, list):
        return " / ".join(fmt(v) for v in value)
    if isinstance(value, dict) and set(value) == {"range"}:
        return "-".join(fmt(v) for v in value["range"])
    return str(value).replace("|", "/").replace("\n", " ")


def load_text(record):
    load = record.get("load") or {}
    if load.get("start") is not None:
        text = f"{load['start'][0]:.1f}-{load['end'][0]:.1f}" if load.get("end") else f"{load['start'][0]:.1f}"
        return text + (f" ({load['as_stated']})" if load.get("as_stated") else "")
    return load.get("as_stated") or "-"


def date_text(record):
    return record.get("date") or record.get("date_as_stated") or "-"


def link(record, base):
    rel = os.path.relpath(record["_path"], ROOT / base)
    return f"[{record['_path'].stem}]({rel})"


def baseline_row(record, case):
    for row in record.get("baseline") or []:
        if row.get("case") == case:
            return row
    return {}


def render_bench(name, records, base):
    """The table of every record of bench ``name``, newest first."""
    mine = [r for r in records if r["bench"] == name]
    mine.sort(key=lambda r: (r.get("date") or "", r["_path"].name), reverse=True)
    columns = COLUMNS.get(name)
    if columns is None:
        keys = []
        for r in mine:
            for row in r["figures"]:
                keys += [k for k in row if k != "case" and k not in keys]
        columns = [(k, k) for k in keys[:6]]
    shown = {k for k, _ in columns}
    lines = ["| date (UTC) | commit | load | case | " + " | ".join(t for _, t in columns) + " | more |",
             "|" + "---|" * (len(columns) + 5)]
    for r in mine:
        first = True
        for row in r["figures"] or [{}]:
            base_row = baseline_row(r, row.get("case"))
            cells = []
            for key, _ in columns:
                if key.startswith("baseline:"):
                    cells.append(fmt(base_row.get(key[len("baseline:"):])))
                else:
                    cells.append(fmt(row.get(key)))
            more = "; ".join(f"{k} {fmt(v)}" for k, v in row.items() if k not in shown and k != "case")
            head = [f"{date_text(r)} ({link(r, base)})", f"`{r['commit']}`" if r["commit"] else "-",
                    load_text(r)] if first else ["", "", ""]
            lines.append("| " + " | ".join(head + [fmt(row.get("case"))] + cells + [more]) + " |")
            first = False
    lines.append("")
    lines.append("Commands:")
    lines.append("")
    for r in mine:
        extra = f" (transcribed from {r['transcribed_from']})" if r.get("transcribed_from") else ""
        note = f" {r['notes'].rstrip('.')}." if r.get("notes") else ""
        lines.append(f"- {link(r, base)}: `{r['command']}`{extra}.{note}")
    return "\n".join(lines) + "\n"


def matches(row, selector):
    for key, want in selector.items():
        have = row.get(key)
        if key == "case" and isinstance(have, str):
            if not have.startswith(want):
                return False
        elif have != want:
            return False
    return True


def latest(records, bench, selector, metric):
    """(record, row) of the newest record of ``bench`` with a row matching ``selector`` that has
    ``metric``; (None, None) if none."""
    mine = [r for r in records if r["bench"] == bench]
    mine.sort(key=lambda r: (r.get("date") or "", r["_path"].name), reverse=True)
    for r in mine:
        for row in r["figures"]:
            if matches(row, selector) and row.get(metric) is not None:
                return r, row
    return None, None


def render_status(records, base):
    lines = ["| goal | latest | state | when, record |", "|---|---|---|---|"]
    for goal, bench, selector, metric, unit, test in GOALS:
        r, row = latest(records, bench, selector, metric)
        if r is None:
            lines.append(f"| {goal} | no record | - | - |")
            continue
        value = row[metric]
        ends = value["range"] if isinstance(value, dict) and "range" in value else [value]
        if test is None or not all(isinstance(v, (int, float)) for v in ends):
            state = "-"
        else:
            state = "met" if all(test(v) for v in ends) else "**not met**"
        commit = f"`{r['commit']}`" if r["commit"] else "commit not stated"
        lines.append(f"| {goal} | {fmt(value)} {unit} | {state} | {date_text(r)}, {commit} ({link(r, base)}) |")
    return "\n".join(lines) + "\n"


def render(name, records, base):
    if name == "status":
        return render_status(records, base)
    return render_bench(name, records, base)


def validate(records):
    """Problems with the records: missing keys, unknown schema version, rows without a case."""
    problems = []
    for r in records:
        where = os.path.relpath(r["_path"], ROOT)
        for key in REQUIRED:
            if key not in r:
                problems.append(f"{where}: no {key!r}")
        if r.get("schema_version") != SCHEMA_VERSION:
            problems.append(f"{where}: schema_version {r.get('schema_version')!r}")
        if r.get("bench") != r["_path"].parent.name:
            problems.append(f"{where}: bench {r.get('bench')!r} in folder {r['_path'].parent.name!r}")
        for row in (r.get("figures") or []) + (r.get("baseline") or []):
            if not isinstance(row, dict) or "case" not in row:
                problems.append(f"{where}: a row without 'case'")
    return problems


def regenerate(text, records, base):
    """``text`` with every generated block rendered again."""
    def replace(m):
        return m.group(1) + render(m.group("name"), records, base) + m.group(4)
    return BLOCK.sub(replace, text)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if a generated block differs from the records")
    parser.add_argument("--records", default=str(RECORDS), help="records folder (default bench/records)")
    args = parser.parse_args(argv)
    records = read_records(args.records)
    problems = validate(records)
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 1
    stale = []
    for name in FILES:
        path = ROOT / name
        text = path.read_text()
        if not BLOCK.search(text):
            print(f"{name}: no generated block", file=sys.stderr)
            return 1
        new = regenerate(text, records, Path(name).parent)
        if new != text:
            stale.append(name)
            if not args.check:
                with formats.atomic_write(path) as tmp:
                    Path(tmp).write_text(new)
    if args.check and stale:
        print(f"stale generated blocks in {', '.join(stale)}: run .venv/bin/python -m bench.report",
              file=sys.stderr)
        return 1
    print(f"{len(records)} records; " + (f"rewrote {', '.join(stale)}" if stale and not args.check
                                          else "generated blocks up to date"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
