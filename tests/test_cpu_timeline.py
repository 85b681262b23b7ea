"""The per-core timeline of the Rerun view: a lane per task on its CPU, up from each step's
start to its end, in the run's time, with misses crossed (ours red, the machine's grey)."""

import numpy as np



def _rows(rrd):
    """A Rerun file's (entity -> [(sim_time ns, {component: value})] by time, entity -> static components)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows, static = {}, {}
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        columns = {n: batch.column(n).to_pylist() for n in names}
        entity = chunk.entity_path.lstrip("/")
        if chunk.is_static:
            static.setdefault(entity, {}).update({n: v[-1] for n, v in columns.items() if v[-1] is not None})
            continue
        for i, t in enumerate(batch.column("sim_time").cast(pa.int64()).to_pylist()):
            rows.setdefault(entity, []).append((t, {n: columns[n][i] for n in names if columns[n][i] is not None}))
    return {e: sorted(r, key=lambda r: r[0]) for e, r in rows.items()}, static

PERIODS = {"plant": 1_000_000, "mpc": 10_000_000}
T0 = 7_000_000_000


def _steps(n, period, offset=0, tet=30_000):
    steps = np.arange(n)
    release = T0 + offset + steps * period
    start = release + 2_000
    return steps, release, start, start + tet


def test_each_tasks_steps_are_up_on_its_cpus_lane_from_start_to_end_in_run_time(tmp_path):
    import rerun as rr

    from plant_node.task import PlantTask
    from rt_target.recording.live import RerunLayout

    rec = rr.RecordingStream("rt_target_test", recording_id="timeline")
    rrd = tmp_path / "timeline.rrd"
    rec.save(str(rrd))
    cpus = {"plant": 1, "mpc": 0}
    layout = RerunLayout(rec, 0.001, PERIODS, "plant", PlantTask, {"mpc": [3]}, cpus=cpus)
    mpc = _steps(6, PERIODS["mpc"], offset=500_000, tet=900_000)
    ran = np.ones(6, bool)
    ran[4] = False  # skipped
    mpc_end = mpc[3].copy()
    mpc_end[1] = mpc[1][1] + 12_000_000  # a miss (the machine's), and step 3 one of ours
    mpc_end[3] = mpc[1][3] + 10_500_000
    layout.timing("mpc", mpc[0], mpc[1], mpc[2], mpc_end, ran)  # before the clock task's first step: it waits
    plant = _steps(60, PERIODS["plant"])
    layout.timing("plant", *plant)
    layout.finish()
    rec.flush()
    rec.disconnect()
    rows, static = _rows(rrd)

    def series(entity):
        return np.array([t for t, _ in rows[entity]]), np.array([r["Scalars:scalars"][0] for _, r in rows[entity]])

    def ns(times_ns):  # run time, as the layout sends it (seconds) and Rerun keeps it (whole ns)
        return np.round((np.asarray(times_ns) - T0) / 1e9 * 1e9).astype(np.int64)

    t, y = series("timeline/cpu1/plant")
    edges = np.column_stack([plant[2] - 1, plant[2], plant[3], plant[3] + 1]).ravel()  # a nanosecond apart
    assert t.tolist() == ns(edges).tolist()
    assert y.tolist() == [0.0, 0.8, 0.8, 0.0] * 60
    t, y = series("timeline/cpu0/mpc")
    ran_steps = np.flatnonzero(ran)
    edges = np.sort(np.column_stack([mpc[2][ran] - 1, mpc[2][ran], mpc_end[ran], mpc_end[ran] + 1]).ravel())
    assert t.tolist() == ns(edges).tolist() and t.size == 4 * ran_steps.size
    ours, machine = series("timeline/cpu0/misses_ours")[0], series("timeline/cpu0/misses_machine")[0]
    # steps 3 (late) and 4 (skipped, crossed at its release): one episode, ours by its first step
    assert ours.tolist() == ns([mpc[1][4], mpc_end[3]]).tolist()
    assert machine.tolist() == ns([mpc_end[1]]).tolist()
    assert static["timeline/cpu1/plant"]["SeriesLines:names"] == ["plant"]


def test_the_blueprint_has_a_timeline_view_per_cpu_framed_before_the_cursor():
    from plant_node.task import PlantTask
    from rt_target.recording.live import RerunLayout

    def views(container):
        for item in getattr(container, "contents", []):
            if hasattr(item, "origin"):
                yield item
            yield from views(item)

    blueprint = RerunLayout.blueprint(list(PERIODS), PlantTask, 70.0, PERIODS, cpus={"plant": 1, "mpc": 0})
    origins = {str(v.origin) for v in views(blueprint.root_container)}
    assert {"/timeline/cpu0", "/timeline/cpu1"} <= origins or {"timeline/cpu0", "timeline/cpu1"} <= origins
    blueprint = RerunLayout.blueprint(list(PERIODS), PlantTask, 70.0, PERIODS)
    assert not any("timeline" in str(v.origin) for v in views(blueprint.root_container))
