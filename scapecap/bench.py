"""``make bench``: run every stage's ``bench()`` and print one table.

Each stage module ``scapecap/<stage>/bench.py`` exposes ``bench() -> list[dict]`` with rows
``{"name", "value", "unit", "target"}`` (target optional, a string such as ">= 60").
Timings are wall clock on this machine; compare variants as ratios within one run.
"""

from __future__ import annotations

import importlib
import platform
import sys
import time
import traceback

import click

STAGES = ["calib", "body", "render", "background", "track", "fit"]


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def met(value, target) -> str:
    """'yes'/'no' for a target like '>= 60' or '<= 3'; '' when there is none."""
    if not target or not isinstance(value, (int, float)):
        return ""
    op, _, num = str(target).partition(" ")
    try:
        t = float(num)
    except ValueError:
        return ""
    checks = {">=": value >= t, "<=": value <= t, ">": value > t, "<": value < t}
    if op not in checks:
        return ""
    return "yes" if checks[op] else "no"


@click.command()
@click.option("--stages", default=",".join(STAGES), show_default=True, help="Comma-separated stages to run.")
def main(stages):
    """Print the benchmark table of the chosen stages."""
    rows = []
    t0 = time.perf_counter()
    for stage in [s.strip() for s in stages.split(",") if s.strip()]:
        try:
            module = importlib.import_module(f"scapecap.{stage}.bench")
        except ModuleNotFoundError:
            continue
        click.echo(f"running {stage} ...", err=True)
        try:
            for r in module.bench():
                rows.append({"stage": stage, **r})
        except Exception as e:  # a failing benchmark is reported, the others still run
            traceback.print_exc()
            rows.append({"stage": stage, "name": "FAILED", "value": f"{e.__class__.__name__}: {e}", "unit": "", "target": ""})
    header = ("stage", "benchmark", "value", "unit", "target", "met")
    table = [header] + [
        (r["stage"], r["name"], _fmt(r["value"]), r.get("unit", ""), r.get("target", "") or "", met(r["value"], r.get("target")))
        for r in rows
    ]
    widths = [max(len(str(row[i])) for row in table) for i in range(len(header))]
    click.echo(f"scapecap benchmarks on {platform.node()} ({platform.machine()}, Python {sys.version.split()[0]})")
    for i, row in enumerate(table):
        click.echo("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip())
        if i == 0:
            click.echo("  ".join("-" * w for w in widths))
    click.echo(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
