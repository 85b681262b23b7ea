"""What an agent checks of a launch before it writes anything: every name that becomes a
path or a key, every path, and every task module the scenario names
(rt_target.config.code_policy). A launch that fails one is refused in one line."""

from __future__ import annotations

import math
import re

from rt_target.config.bundle import layer_texts
from rt_target.config.code_policy import CodePolicy, layer_factories, refusal
from rt_target.transport.credentials import SECRET_FILE, USERS_FILE

RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")  # a directory name and a key chunk: no / . * $ #
NODE_NAME = re.compile(r"[A-Za-z0-9_]{1,64}")
MAX_NODES = 64


class LaunchRefused(ValueError):
    """A launch that is not run (one line, for the launcher)."""


def check_launch(request, host: str, hosted, tls: bool, policy: CodePolicy) -> None:
    """LaunchRefused unless `request` is a launch host `host`'s agent may run: `hosted`, the
    run ids it has had; `tls`, whether its links are TLS; `policy`, the modules it imports."""
    if not isinstance(request, dict):
        raise LaunchRefused("a launch must be a JSON object")
    run_id = request.get("run_id")
    if not isinstance(run_id, str) or not RUN_ID.fullmatch(run_id):
        raise LaunchRefused(f"run_id {run_id!r}: must be 1-64 letters, digits, - and _ (no path, no key chunk)")
    config = request.get("config")
    if not isinstance(config, dict) or config.get("run_id") != run_id:
        raise LaunchRefused(f"run {run_id}: its config is not the run's")
    if run_id in hosted:
        raise LaunchRefused(f"run {run_id}: this agent already runs (or ran) it")
    nodes = config.get("nodes")
    if not isinstance(nodes, dict) or not 0 < len(nodes) <= MAX_NODES:
        raise LaunchRefused(f"run {run_id}: config.nodes must name 1..{MAX_NODES} nodes")
    for name in nodes:
        if not NODE_NAME.fullmatch(str(name)):
            raise LaunchRefused(f"node {name!r}: a node's name is 1-64 letters, digits and _")
    mine = request.get("nodes")
    hosts = config.get("node_hosts") or {}
    if not isinstance(mine, list) or not mine:
        raise LaunchRefused(f"run {run_id}: names no node to start here")
    for name in mine:
        if name not in nodes or hosts.get(name) != host:
            raise LaunchRefused(f"node {name!r}: not a node the run puts on host {host}")
        if not isinstance(nodes[name], dict) or nodes[name].get("role") != "task":
            raise LaunchRefused(f"node {name!r}: only task nodes run on another host (role {nodes[name].get('role')!r})")
    for name in mine:
        public = (config.get("public_endpoints") or {}).get(name)
        scheme = "tls" if tls else "tcp"
        if public is not None and not re.fullmatch(rf"{scheme}/[\w.:\[\]-]+:\d+", str(public)):
            raise LaunchRefused(f"node {name}: public endpoint {public!r}: must be {scheme}/ADDRESS:PORT")
    credentials = request.get("credentials")
    if not isinstance(credentials, dict) or set(credentials) - {SECRET_FILE, USERS_FILE}:
        raise LaunchRefused(f"run {run_id}: credentials must be the files {SECRET_FILE} and {USERS_FILE} only")
    for value in ("stall_s", "link_timeout_s"):
        number = request.get(value)
        if not isinstance(number, (int, float)) or not math.isfinite(number) or not 0 < number <= 600:
            raise LaunchRefused(f"{value} = {number!r}: must be a number of seconds in (0, 600]")
    layers = request.get("scenario") or []
    if not isinstance(layers, list):
        raise LaunchRefused(f"run {run_id}: its scenario must be a list of layers")
    try:
        factories = layer_factories(layer_texts(layers))
    except Exception as exc:  # noqa: BLE001 - a layer that is no scenario: its reason, in one line
        raise LaunchRefused(f"run {run_id}: its scenario does not load ({exc})") from None
    why = refusal(factories, policy.allow, policy.accept_code, host)
    if why:
        raise LaunchRefused(why)
