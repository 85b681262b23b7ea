"""A scenario as text, to carry to another host: every layer laid over the default, and the
task modules its file factories name (with the modules beside them that they import), so
that the host runs what this one would."""

from __future__ import annotations

import tomllib
from pathlib import Path

from rt_target.config.graph import sibling_modules
from rt_target.config.scenario import builtin_scenarios, file_factories, layers_of, scenario_layer_text


def bundle(path) -> list[dict]:
    """[{"name", "text", "builtin", "modules": {relative path: text}}], layer by layer (a
    built-in layer goes by its name)."""
    out = []
    for layer in layers_of(path):
        builtin = isinstance(layer, str) and layer in builtin_scenarios() and not Path(layer).exists()
        source, text = scenario_layer_text(layer)
        modules = {}
        for module in [] if builtin else file_factories(tomllib.loads(text)):
            file = Path(str(layer)).resolve().parent / module
            if file.is_file() and ".." not in Path(module).parts:
                modules[module] = file.read_text()
                for sibling in sibling_modules(file):
                    modules[str(Path(module).parent / sibling)] = (file.parent / sibling).read_text()
        out.append({"name": Path(source).name, "text": text, "builtin": builtin, "modules": modules})
    return out


def _layer_name(layer: dict) -> str:
    name = layer.get("name") if isinstance(layer, dict) else None
    if layer.get("builtin") if isinstance(layer, dict) else False:
        if name not in builtin_scenarios():
            raise ValueError(f"scenario layer {name!r}: not a built-in scenario ({', '.join(builtin_scenarios())})")
        return name
    if not isinstance(name, str) or not name.endswith(".toml") or Path(name).name != name or name.startswith("."):
        raise ValueError(f"scenario layer {name!r}: must be a file name ending in .toml, with no directory")
    if not isinstance(layer.get("text"), str):
        raise ValueError(f"scenario layer {name!r}: has no text")
    return name


def layer_texts(layers: list[dict]) -> list[str]:
    """The TOML text of every layer of a bundle, built-in ones from this host's copy."""
    names = [_layer_name(layer) for layer in layers]
    return [scenario_layer_text(name)[1] if layer.get("builtin") else layer["text"] for name, layer in zip(names, layers)]


def unpack(layers: list[dict], directory: Path, accept_code: bool = True) -> list[str] | None:
    """Write a bundle under `directory`; the scenario path to load (None: the default). The
    task modules it carries are written only with `accept_code` (an agent's --accept-code)."""
    paths = []
    for i, layer in enumerate(layers):
        name = _layer_name(layer)
        if layer.get("builtin"):
            paths.append(name)
            continue
        d = Path(directory) / f"layer{i + 1}"
        d.mkdir(parents=True, exist_ok=True)
        (d / name).write_text(layer["text"])
        for module, text in (layer.get("modules") or {}).items() if accept_code else ():
            if (".." in Path(module).parts or Path(module).is_absolute() or not str(module).endswith(".py")
                    or not isinstance(text, str)):  # fmt: skip
                raise ValueError(f"task module {module!r}: must be a .py file inside its layer's folder")
            target = d / module
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
        paths.append(str(d / name))
    return paths or None
