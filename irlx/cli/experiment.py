"""``irlx experiment run`` and ``irlx report``: the paper's experiments and the tables and figures of their records."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

from irlx import api
from irlx.cli.common import Typer, err, handled, out
from irlx.errors import require_regular

app = Typer(help="Run the paper's experiments declared in experiments/*.toml.")


@app.command("run")
@handled
def experiment_run(
    file: Annotated[Path, typer.Argument(help="Experiment file, e.g. experiments/minigolf.toml.")],
    fast: Annotated[bool, typer.Option("--fast", help="Use the file's small [fast] preset.")] = False,
    jobs: Annotated[int, typer.Option(help="Parallel local processes (without --scheduler).")] = 1,
    scheduler: Annotated[str | None, typer.Option(help="Run on the Dask cluster at this scheduler address, e.g. "
                                                       "tcp://HOST:8786 (needs pip install 'irlx[dask]').",
                                                  show_default=False)] = None,
    force: Annotated[bool, typer.Option("--force", help="Rerun runs already logged.")] = False,
    results: Annotated[Path, typer.Option(help="Results folder; records go to RESULTS/<name>/runs.jsonl.")] = Path(
        "results"),
) -> None:
    """Run every (setting, repetition) of an experiment not yet logged, one JSON record per run.

    Runs go to a local pool of --jobs processes, or with --scheduler to a Dask cluster whose
    workers need only irlx installed; either way this process alone writes runs.jsonl.
    """
    require_regular(file, "an experiment file")  # a pipe would block its first read for ever
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                   TimeElapsedColumn(), console=err, disable=not err.is_terminal)
    task: list[TaskID] = []

    def start(description: str, total: int) -> None:
        task.append(bar.add_task(description, total=total))

    def advance(record: dict[str, Any]) -> None:
        bar.advance(task[0])

    with bar:
        run = api.run_experiment(file, fast=fast, jobs=jobs, force=force, results=results, on_start=start,
                                 on_record=advance, scheduler=scheduler)
    out.print(f"{run.name}: {run.computed} runs done, {len(run.records)} records in {run.log}")


@handled
def report(
    which: Annotated[str, typer.Argument(help="table1, fig3, fig5, surface, clustering, learners or all; each "
                                              "covers every experiment of its environment.")],
    results: Annotated[Path, typer.Argument(help="Results folder holding <experiment>/runs.jsonl.")],
    out_dir: Annotated[Path | None, typer.Option("--out", help="Where to write (default: RESULTS).")] = None,
    readme: Annotated[Path | None, typer.Option(help="Then fill this file's <!-- irlx report: NAME --> ... "
                                                     "<!-- /irlx report --> blocks with the reports NAME.md (a "
                                                     "block whose report is not rendered keeps its text).",
                                                show_default=False)] = None,
) -> None:
    """Render tables and figures from logged records alone, never recomputing."""
    for path in api.report(which, results, out_dir, readme):
        out.print(f"wrote {path}")
    if readme is not None:
        from irlx.experiments.report import unfilled_blocks

        kept = unfilled_blocks(readme, out_dir or results)
        if kept:
            err.print(f"{readme}: kept the text of {', '.join(kept)} as it was: no {kept[0]}.md under"
                      f" {out_dir or results} (run and render its experiment to refresh it)", soft_wrap=True)
