"""Wire protocols, chosen by name like python-can interfaces.

``protocol = "mit"`` in the joint map picks ``drivers.protocols.mit``;
``"odrive"`` picks ``drivers.protocols.odrive``.  A third protocol (CyberGear,
moteus, ...) is one new module with pure codec functions and one
``drivers.protocols.base.Protocol`` subclass, registered here in
``PROTOCOLS`` or by a plugin through the ``hil.protocols`` entry-point group
(``name = "package.module:Class"``).  Modules are imported on first use.

Public API::

    PROTOCOLS: dict[str, tuple[str, str]]      name -> (module, class)
    get_protocol(name) -> type[Protocol]       ProtocolNotFound (a LookupError)
                                               naming the known ones otherwise
    register_protocol(name, "module:Class")    add one at run time
    available_protocols() -> list[str]
"""

from __future__ import annotations

import importlib

from drivers.errors import ProtocolNotFound

PROTOCOLS: dict[str, tuple[str, str]] = {
    "mit": ("drivers.protocols.mit", "MitProtocol"),
    "odrive": ("drivers.protocols.odrive", "ODriveProtocol"),
}

ENTRY_POINT_GROUP = "hil.protocols"
_loaded: dict[str, type] = {}


def _entry_points() -> dict[str, tuple[str, str]]:
    try:
        from importlib.metadata import entry_points
        found = {}
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            module, _, attr = ep.value.partition(":")
            found[ep.name] = (module, attr)
        return found
    except Exception:  # a broken plugin must not break the built-in protocols
        return {}


def available_protocols() -> list[str]:
    return sorted(set(PROTOCOLS) | set(_entry_points()))


def register_protocol(name: str, target: str) -> None:
    """Register ``target`` ("module:Class") under ``name``."""
    module, _, attr = target.partition(":")
    if not module or not attr:
        raise ValueError(f"protocol target must be 'module:Class', got {target!r}")
    PROTOCOLS[name] = (module, attr)
    _loaded.pop(name, None)


def get_protocol(name: str) -> type:
    """The adapter class registered as ``name``."""
    cls = _loaded.get(name)
    if cls is not None:
        return cls
    target = PROTOCOLS.get(name) or _entry_points().get(name)
    if target is None:
        raise ProtocolNotFound(f"unknown protocol {name!r}; known: "
                               f"{', '.join(available_protocols())}")
    module = importlib.import_module(target[0])
    cls = getattr(module, target[1])
    _loaded[name] = cls
    return cls
