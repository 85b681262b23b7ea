"""The study's cases: noise case x controller x identification method, and the scenario of each.

A method is a set of `[dmdc]` options (and `[mpc]` ones, for the state estimator) laid
over the scenario's own sections, so the study runs whatever scenario it is given; by
default the scenario's `[dmdc]` is our plain DMDc.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

NOISES = ("clean", "medium", "high")


@dataclass(frozen=True)
class Method:
    key: str
    label: str
    dmdc: dict  # [dmdc] options over the scenario's
    why: str
    mpc: dict = field(default_factory=dict)  # [mpc] options over the scenario's


METHODS = (
    Method(
        "thesis",
        "thesis's DMDc",
        {"input_sampling": "instant", "sensor_alignment": "none", "nuisance_terms": ()},
        "the thesis's algorithm as printed: instantaneous samples u(t_k), y(t_k), least squares",
    ),
    Method("default", "DMDc (default)", {}, "our default: the thesis's DMDc (eq 2.11) on delay-consistent samples (docs/dmdc.md)"),
    Method(
        "iv",
        "IV DMDc",
        {"regression": "instrumental_variables"},
        "the default's samples, G by instrumental variables (identification alone, measured states to the MPC)",
    ),
    Method(
        "robust",
        "IV DMDc + Kalman",
        {"regression": "instrumental_variables"},
        "instrumental variables, and a Kalman filter on the discovered model in front of the MPC",
        {"state_estimator": "kalman"},
    ),
    Method(
        "adaptive",
        "IV DMDc + Kalman, adaptive",
        {"regression": "instrumental_variables", "adaptive": True},
        "the robust method with the model re-estimated online (RLS with forgetting) and republished every second",
        {"state_estimator": "kalman"},
    ),
)
METHOD_KEYS = tuple(m.key for m in METHODS)
ROBUST = "robust"


def method(key: str) -> Method:
    for m in METHODS:
        if m.key == key:
            return m
    raise KeyError(f"method {key!r}: must be one of {', '.join(METHOD_KEYS)}")


def scenario_for(base, noise: str, seed: int, method_key: str | None):
    """The base scenario with a noise case and seed, and (MPC) a method's options."""
    scenario = base.with_run_options(noise_case=noise, seed=seed)
    if method_key is None:
        return scenario
    chosen = method(method_key)
    controller, identifier = roles(scenario)
    scenario = scenario.with_config(identifier, replace(scenario.config_of(identifier), **chosen.dmdc))
    return scenario.with_config(controller, replace(scenario.config_of(controller), **chosen.mpc))


def roles(scenario) -> tuple[str, str]:
    """(the controller, the identifier feeding its model) of the scenario's graph: the study
    varies their [mpc] and [dmdc] tables."""
    graph = scenario.graph
    controller = graph.controller()
    identifier = next(source for name, source in graph[controller].inputs.items()
                      if graph.task_class(controller).inputs[name].signal == "model")  # fmt: skip
    return controller, identifier


def case_key(noise: str, controller: str, method_key: str | None) -> str:
    """The name of one study.json entry, e.g. "high/mpc/robust" or "high/classic"."""
    return f"{noise}/{controller}" + (f"/{method_key}" if controller != "classic" else "")


def seeds_for(noise: str, seeds: tuple[int, ...]) -> tuple[int, ...]:
    """Clean data are noise-free: every seed gives the same run, so one is enough."""
    return seeds[:1] if noise == "clean" else seeds
