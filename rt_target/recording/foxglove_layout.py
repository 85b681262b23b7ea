"""A Foxglove layout with the panels of the Rerun view, for a scenario's recordings
(`rt-target layout`; the default scenario's is docs/foxglove-layout.json).

Built with the layout classes of Foxglove's SDK, so the file is the format Foxglove
imports (Layouts > Import). Panels, as in the Rerun blueprint (rt_target/recording/live.py):
the clock task's signals (its class's `foxglove_plots`), the aircraft in 3-D following its
frame (where the recording has /foxglove/tf), per task TET, release latency and response
time (end - release) in us, the flight phase, the events (/foxglove/log) and each
published model's eigenvalues (continuous, 1/s).
"""

from __future__ import annotations

from rt_target.recording.foxglove import BODY, LOG_TOPIC, MAP


def _fl():
    import foxglove.layouts as fl

    return fl


def _plot(title: str, paths: list[tuple[str, str]], y_label: str | None = None):
    fl = _fl()
    series = [fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime") for path, label in paths]
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True, legend_display="top",
                                                          is_synced=True, y_axis_label=y_label))  # fmt: skip


def _row(*panels, proportions=None):
    fl = _fl()
    proportions = proportions or [1] * len(panels)
    return fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=p, content=c)
                                                     for p, c in zip(proportions, panels)])  # fmt: skip


def _column(*contents, proportions=None):
    fl = _fl()
    proportions = proportions or [1] * len(contents)
    return fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=p, content=c)
                                                        for p, c in zip(proportions, contents)])  # fmt: skip


def layout(scenario) -> str:
    """The layout, as the JSON Foxglove imports."""
    fl = _fl()
    graph = scenario.graph
    clock = graph.clock.name
    clock_cls = graph.task_class(clock)
    tasks = sorted(graph.active_names, key=lambda n: n != clock)
    tick_topic = f"/{clock}/tick"
    plots = [_plot(title, [(tick_topic + path, label) for path, label in paths])
             for title, paths in getattr(clock_cls, "foxglove_plots", {}).items()]  # fmt: skip
    rows = [_row(*plots[i:i + 2]) for i in range(0, len(plots), 2)]
    if hasattr(clock_cls, "live_pose"):
        view = fl.ThreeDeePanel(title="aircraft (follows it)", config=fl.ThreeDeeConfig(
            follow_tf=BODY, follow_mode="follow-pose", fixed_frame=MAP))  # fmt: skip
        rows = [_row(view, _column(*rows[:2]), proportions=[1, 2]), *rows[2:]]
    tick_ns = 1_000_000_000 // scenario.tick_hz
    timing = [_plot(f"{task}: TET, latency, response (us); period {tick_ns * graph[task].period_ticks / 1e3:g} us",
                    [(f"/{task}/timing.tet_us", "TET"), (f"/{task}/timing.latency_us", "release latency"),
                     (f"/{task}/timing.response_us", "response: end - release")], "us")
              for task in tasks]  # fmt: skip
    bottom = [fl.StateTransitionsPanel(title="phase", config=fl.StateTransitionsConfig(
                  paths=[fl.StateTransitionsSeries(value=f"{tick_topic}.phase", label="phase")], is_synced=True)),
              fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=LOG_TOPIC, show_name=True,
                                                              show_level=True))]  # fmt: skip
    models = [name for name in tasks if "model" in graph.task_class(name).outputs.values()]
    if models and hasattr(clock_cls, "linearization"):
        series = [fl.PlotSeries(value=f"/{name}/model.eigenvalues.im[:]", label=f"{name}: discovered",
                                timestamp_method="receiveTime", show_line=False) for name in models]  # fmt: skip
        bottom.append(fl.PlotPanel(title="eigenvalues (1/s): imaginary against real", config=fl.PlotConfig(
            paths=series, x_axis_val="currentCustom", x_axis_path=fl.PlotXAxisPath(
                value=f"/{models[0]}/model.eigenvalues.re[:]"), x_axis_label="real (1/s)", y_axis_label="imaginary (1/s)",
            show_legend=True, legend_display="top")))  # fmt: skip
    content = _column(*rows, _row(*timing), _row(*bottom), proportions=[3] * (len(rows) + 1) + [2])
    return fl.Layout(content=content).to_json()
