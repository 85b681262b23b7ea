"""Which task modules an agent imports: its own built-in ones, the modules it was started to
allow, and code from the launcher only when it was told to accept it.

A factory names a module ("package.module:Class") or a file ("my_task.py:MyTask"). An
agent imports, by default, only the modules of the packages both hosts' code fingerprint
covers (`BUILTIN_PACKAGES`); `rt-target agent --allow-module PKG.MOD` adds a module,
imported from that host's own installation (nothing of it comes over the wire); with
`--accept-code` the agent also writes and imports the files a launcher's scenario carries.
Both the launcher (from the agent's `hello`) and the agent check every factory of the
scenario, active or not (loading a scenario imports them all), before anything starts.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass

BUILTIN_PACKAGES = ("rt_target", "plant_node", "mpc_node", "dmdc_node")
MODULE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


@dataclass(frozen=True)
class CodePolicy:
    """Which task modules an agent imports besides the built-in ones."""

    allow: tuple[str, ...] = ()  # --allow-module
    accept_code: bool = False  # --accept-code

    def as_dict(self) -> dict:
        return {"allow": list(self.allow), "accept_code": self.accept_code}


def factory_module(spec: str) -> str:
    return str(spec).rpartition(":")[0]


def is_module_name(name: str) -> bool:
    return bool(MODULE_NAME.fullmatch(name))


def is_builtin(module: str) -> bool:
    parts = module.split(".")
    return is_module_name(module) and parts[0] in BUILTIN_PACKAGES and "__main__" not in parts


def refused_factories(factories: dict[str, str], allowed, accept_code: bool) -> dict[str, str]:
    """key -> factory of those an agent with this policy does not import."""
    if accept_code:
        return {}
    allowed = set(allowed)
    return {key: spec for key, spec in factories.items()
            if not (is_builtin(factory_module(spec)) or factory_module(spec) in allowed)}  # fmt: skip


def refusal(factories: dict[str, str], allowed, accept_code: bool, host: str) -> str | None:
    """One line: the first factory host `host`'s agent does not import, and how it would."""
    refused = refused_factories(factories, allowed, accept_code)
    if not refused:
        return None
    key, spec = next(iter(refused.items()))
    module = factory_module(spec)
    what = (f"a file the launcher would send" if module.endswith(".py") or not is_module_name(module)
            else "a module that is neither built-in nor allowed there")  # fmt: skip
    allows = ", ".join(sorted(set(allowed))) or "none"
    return (f"{key} = {spec!r}: host {host}'s agent does not import it ({what}; it imports the modules of "
            f"{', '.join(BUILTIN_PACKAGES)} and --allow-module ones: {allows}); install the module there and start "
            f"the agent with --allow-module PKG.MOD, or with --accept-code to run the launcher's files")  # fmt: skip


def layer_factories(texts: list[str]) -> dict[str, str]:
    """tasks.NAME.factory -> its factory, for scenario layers (TOML texts) laid over the
    default, without importing anything."""
    from rt_target.config.scenario import _overlay, default_scenario_text

    data = tomllib.loads(default_scenario_text())
    for i, text in enumerate(texts):
        data = _overlay(data, tomllib.loads(text), f"layer {i + 1}")
    return {f"tasks.{name}.factory": str(entry.get("factory", "")) for name, entry in (data.get("tasks") or {}).items()
            if isinstance(entry, dict)}  # fmt: skip
