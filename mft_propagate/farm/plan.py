"""A farm plan: the command lines a render farm runs for one shot, with their dependencies.

Pair tasks (one per chunk of target frames) are independent of each other and may run in any
order, on any machines that see the source and the cache folder; the chain task depends on
all of them. Every task is idempotent: a task run again (a farm retry) reuses what is done.
"""
from __future__ import annotations

import json
import shlex
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

PROGRAM = "mft-propagate"
FORMAT = 1


@dataclass
class Task:
    """One farm task: `argv` is the command, `command` the same as one shell line.

    kind: 'pairs' or 'chain'; frames: the target frames (first, last) of a pairs task, source
    frame numbers, inclusive; depends: names of the tasks that must finish first.
    """

    name: str
    kind: str
    argv: list[str]
    frames: tuple[int, int] | None = None
    depends: list[str] = field(default_factory=list)

    @property
    def command(self) -> str:
        return shlex.join(self.argv)


@dataclass
class FarmPlan:
    """The tasks of one shot, pair tasks first, the chain task(s) last (one per reference)."""

    source: str
    references: list[int]
    out_dir: str
    cache_dir: str
    tasks: list[Task]

    @property
    def reference(self) -> int:
        return self.references[0]

    def to_json(self) -> dict:
        """The plan as JSON-able data: {'format', 'source', 'reference' (the first),
        'references', 'out', 'cache', 'tasks': [{'name', 'kind', 'frames', 'argv', 'command',
        'depends'}]}."""
        return {
            "format": FORMAT,
            "source": self.source,
            "reference": self.reference,
            "references": self.references,
            "out": self.out_dir,
            "cache": self.cache_dir,
            "tasks": [{**asdict(task), "command": task.command} for task in self.tasks],
        }

    def to_shell(self) -> str:
        """The plan as a shell script: run top to bottom it does the whole job; a farm runs the
        pair tasks in parallel and the chain task after them."""
        pairs = [t for t in self.tasks if t.kind == "pairs"]
        chains = len(self.tasks) - len(pairs)
        frames = "reference frame" + ("s " if len(self.references) > 1 else " ") + ", ".join(map(str, self.references))
        then = "the chain task, which depends" if chains == 1 else f"{chains} chain tasks (one per reference), each depends"
        lines = [
            f"# mft-propagate farm plan for {self.source}, {frames}:",
            f"# {len(pairs)} pair task(s), independent, any order; then {then} on all of them.",
        ]
        for task in self.tasks:
            after = f" (depends on: {' '.join(task.depends)})" if task.depends else ""
            lines += [f"# task {task.name}{after}", task.command]
        return "\n".join(lines) + "\n"

    def to_json_text(self) -> str:
        return json.dumps(self.to_json(), indent=2) + "\n"


def make_plan(
    source: Path,
    reference: int | Sequence[int],
    targets: Sequence[int],
    chunk: int,
    out_dir: Path,
    cache_dir: Path,
    options: Sequence[str] = (),
    chain_options: Sequence[str] = (),
    program: str = PROGRAM,
) -> FarmPlan:
    """The plan for a shot.

    reference: the reference frame, or several (keyframes): then each pair task computes the
    pairs of all of them (a pair two references need, once) and each reference gets its own
    chain task, writing OUT/refNNNN/.
    targets: the source frame numbers that need pairs (all frames of the shot but a single
    reference), ascending; `chunk` consecutive ones per pair task. options: tracking options
    for every task (e.g. ['--backend', 'raft', '--scale', '0.5']); chain_options: options of the
    chain task only (its --frames, --compression). Paths are made absolute, because farm tasks
    run in other folders. The chain task gets --resume, so a farm retry finishes the job.
    """
    from ..output.references import reference_folder

    references = [reference] if isinstance(reference, int) else list(reference)
    source, out_dir, cache_dir = (str(Path(p).resolve()) for p in (source, out_dir, cache_dir))
    listed = ["--ref", ",".join(map(str, references)), "--cache", cache_dir, *options]
    tasks = []
    for i in range(0, len(targets), chunk):
        first, last = targets[i], targets[min(i + chunk, len(targets)) - 1]
        argv = [program, "pairs", source, "--frames", f"{first}-{last}", *listed]
        tasks.append(Task(f"pairs-{first:04d}-{last:04d}", "pairs", argv, (first, last)))
    pair_tasks = [t.name for t in tasks]
    for r in references:
        out = out_dir if len(references) == 1 else str(reference_folder(out_dir, r))
        chain_argv = [program, "chain", source, "--ref", str(r), "--cache", cache_dir, *options, "--out", out, "--resume", *chain_options]
        name = "chain" if len(references) == 1 else f"chain-ref{r:04d}"
        tasks.append(Task(name, "chain", chain_argv, depends=pair_tasks))
    return FarmPlan(source, references, out_dir, cache_dir, tasks)
