"""Whose each miss of a recorded run was: the verdict `rt-target run --beside` wrote into the
summary.json beside its run.mcap (cyclictest on the task's CPU stalled at the same time:
the machine's; it did not: ours), matched to the recording's own miss episodes. Replay,
the execution profile and `tet`'s picture all mark misses by it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from rt_target.recording.messages import Loaded
from rt_target.runtime.loop import episode_firsts, missed_steps

SUMMARY = "summary.json"  # the run's summary, beside its run.mcap: whose each miss was, after `--beside`


def miss_episode_firsts(log) -> np.ndarray:
    """The first step of each miss episode (consecutive missed or skipped steps) of a
    task's timing log, with misses counted as the attribution after the run counts them
    (rt_target.witness.cyclictest.attribute_misses: the same `missed_steps`)."""
    return episode_firsts(missed_steps(log.release_ns, log.end_ns, log.ran, log.period_ns)[0])


def miss_attribution(loaded: Loaded, timing: dict, command: str) -> tuple[dict[str, list[int]], list[dict]]:
    """(task -> the first steps of its miss episodes that were ours, events saying so) from
    the summary.json beside the recording, written after a run with cyclictest beside its
    tasks. A task is left out, with a warning, when the recording's miss episodes are not
    the ones attributed (a gap in the recording, a summary of another run, a list cut
    short): its misses are then shown unattributed. `command` names who warns."""
    path = Path(loaded.path).parent / SUMMARY
    if not path.is_file():
        return {}, []
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        print(f"rt-target {command}: warning: {path}: unreadable ({exc}); misses shown unattributed", file=sys.stderr)
        return {}, []
    if not isinstance(summary, dict):
        return {}, []
    told = (((summary.get("cyclictest") or {}).get("during") or {}).get("tasks")) or {}
    if not told:
        return {}, []
    run_id = loaded.run.get("run_id")
    if run_id and summary.get("run_id") and summary["run_id"] != run_id:
        print(f"rt-target {command}: warning: {path} is run {summary['run_id']}'s, the recording run {run_id}'s; "
              "misses shown unattributed", file=sys.stderr)  # fmt: skip
        return {}, []
    attribution, events = {}, []
    for task, a in told.items():
        if task not in timing:
            continue
        firsts = set(miss_episode_firsts(timing[task]).tolist())
        ours = [int(step) for step in a.get("ours_first_steps", [])]
        why = None
        if len(ours) < int(a.get("ours", 0)):
            why = f"{SUMMARY} lists {len(ours)} of its {a['ours']} episodes of ours"
        elif len(firsts) != int(a.get("miss_episodes", -1)) or not set(ours) <= firsts:
            why = f"the recording has {len(firsts)} miss episodes, {SUMMARY} attributes {a.get('miss_episodes')}"
        if why:
            print(f"rt-target {command}: warning: {task}: {why}; its misses are shown unattributed", file=sys.stderr)
            continue
        attribution[task] = ours
        events.append({"node": task, "kind": "misses_attributed", "episodes": len(firsts),
                       "machine": len(firsts) - len(ours), "ours": len(ours), "from": f"{SUMMARY}, cyclictest beside"})  # fmt: skip
    return attribution, events


def whose_steps(log, ours_first_steps) -> dict[int, str]:
    """step -> "ours" or "machine's" for every missed or skipped step of a task's timing
    log, by its episode's verdict (`ours_first_steps`: the first steps of ours)."""
    missed = missed_steps(log.release_ns, log.end_ns, log.ran, log.period_ns)[0]
    ours, out, whose = set(ours_first_steps), {}, None
    previous = None
    for step in missed.tolist():
        if previous is None or step != previous + 1:
            whose = "ours" if step in ours else "machine's"
        out[step] = whose
        previous = step
    return out
