"""``vmrt experiment NAME``: the paper's experiments, figures and tables (``vmrt.experiments``).

``vmrt experiment localization|graph|navigation|timing|all [--quick] [--out DIR] [--seed N]``
writes each experiment's figures (PNG), ``table.md`` and ``results.json`` into
``DIR/<name>/`` (default ``experiments/<name>/``); ``all`` runs the four one after another
and writes ``DIR/summary.md``. Exit status 0 when it ran (and, with ``--quick``, its
headline checks held), 1 when a quick check failed, 2 on a usage error.
"""

from __future__ import annotations

from pathlib import Path

import typer

from vmrt.cli.common import err, out


def experiment(
    name: str = typer.Argument(..., help="localization | graph | navigation | timing | all"),
    quick: bool = typer.Option(False, "--quick", help="A small sample (minutes; what the test suite runs)."),
    out_dir: Path = typer.Option(Path("experiments"), "--out", "-o", help="Output folder (one sub-folder each)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sampled starts and targets."),
) -> None:
    """Run an experiment of the paper: figures, a Markdown table and a JSON of its headline numbers."""
    from vmrt.errors import VmrtError
    from vmrt.experiments import NAMES, Context, run_experiment, runner

    names = list(NAMES) if name == "all" else [name]
    for n in names:
        runner(n)  # an unknown name is a usage error before anything runs
    failed: list[str] = []
    results = []
    for n in names:
        ctx = Context(out_dir / n, quick=quick, seed=seed, console=err)
        ctx.say(f"experiment {n}{' (quick)' if quick else ''} -> {ctx.folder}")
        res = run_experiment(n, ctx)
        results.append(res)
        out.print(f"[vmrt] experiment {n}: {res.seconds / 60:.1f} min; wrote {', '.join(p.name for p in res.figures)}, "
                  f"table.md, results.json in {ctx.folder}", soft_wrap=True)
        out.print(res.table, soft_wrap=True)
        for check, ok in res.checks.items():
            out.print(f"[vmrt] check {'passed' if ok else 'FAILED'}: {check}", soft_wrap=True)
            if not ok:
                failed.append(f"{n}: {check}")
    if len(names) > 1:
        summary = out_dir / "summary.md"
        summary.write_text("\n\n".join(f"## {r.name} ({r.seconds / 60:.1f} min)\n\n{r.table.rstrip()}"
                                       for r in results) + "\n")
        out.print(f"[vmrt] wrote {summary}")
    if failed:
        raise typer.Exit(1)
    if not results:
        raise VmrtError("experiment: nothing ran")
