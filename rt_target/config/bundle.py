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


def unpack(layers: list[dict], directory: Path) -> list[str] | None:
    """Write a bundle under `directory`; the scenario path to load (None: the default)."""
    paths = []
    for i, layer in enumerate(layers):
        if layer.get("builtin"):
            paths.append(layer["name"])
            continue
        d = Path(directory) / f"layer{i + 1}"
        d.mkdir(parents=True, exist_ok=True)
        name = Path(layer["name"]).name
        (d / name).write_text(layer["text"])
        for module, text in layer.get("modules", {}).items():
            if ".." in Path(module).parts or Path(module).is_absolute():
                raise ValueError(f"task module {module!r}: must be a path inside its layer's folder")
            target = d / module
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
        paths.append(str(d / name))
    return paths or None
