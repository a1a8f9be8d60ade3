"""The frozen parameters a HIL node needs, without importing the design tooling when it can.

A node needs only `config` (the plant) and `firmware` (the controller) of a
`codegen.design.Design`. Designing imports python-control (seconds on the
host, minutes inside the TCG VM), so the firmware parameters are cached on
disk, keyed by the parameter set (less the scenario section, which the
design does not read) and the source of the code that derives them
(`codegen/design.py`, `design_beyond.py`, `scaling.py`, `config.py`, `firmware_py/params.py`): a changed
parameter or a changed design rule gives a new key, never a stale result. Cache folder: `$DDTRACK_DESIGN_CACHE`, else
`~/.cache/ddtrack/designs`; a folder that cannot be written just means no
cache.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import pickle
from dataclasses import dataclass, replace
from pathlib import Path

from ddtrack.codegen.config import Config
from ddtrack.firmware.params import FirmwareParams

CACHE_ENV = "DDTRACK_DESIGN_CACHE"
_SOURCES = ("ddtrack.codegen.design", "ddtrack.codegen.config", "ddtrack.firmware.params", "ddtrack.codegen.design_beyond", "ddtrack.codegen.scaling")


@dataclass(frozen=True)
class NodeDesign:
    config: Config
    firmware: FirmwareParams


def cache_dir() -> Path:
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "ddtrack" / "designs")


def _sources() -> list[bytes]:
    out = []
    for mod in _SOURCES:
        spec = importlib.util.find_spec(mod)
        out.append(Path(spec.origin).read_bytes() if spec and spec.origin else mod.encode())
    return out


def design_input(cfg: Config) -> Config:
    """The part of the parameters the design reads: all of it, less the scenario section while the design
    code does not mention it (a longer bench run must not miss the cache)."""
    if b"scenario" in _sources()[0]:
        return cfg
    return replace(cfg, scenario=None)


def design_key(cfg: Config) -> str:
    h = hashlib.sha256(repr(design_input(cfg)).encode())
    for src in _sources():
        h.update(src)
    return h.hexdigest()[:32]


def node_design(cfg: Config, use_cache: bool = True) -> NodeDesign:
    path = cache_dir() / f"{design_key(cfg)}.pickle"
    if use_cache:
        try:
            with open(path, "rb") as fh:
                stored_cfg, fw = pickle.load(fh)
            if stored_cfg == design_input(cfg) and isinstance(fw, FirmwareParams):
                return NodeDesign(cfg, fw)
        except (OSError, pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, ImportError):
            pass
    from ddtrack.codegen.design import (
        design,  # python-control: only when there is no cached result
    )

    fw = design(cfg).firmware
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.part")
            with open(tmp, "wb") as fh:
                pickle.dump((design_input(cfg), fw), fh)
            os.replace(tmp, path)
        except OSError:
            pass
    return NodeDesign(cfg, fw)
