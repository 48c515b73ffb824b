"""Lazy attributes for the policy packages: importing a package registers its config (cheap); the model and
processor modules (torch, torchvision, diffusers) load on first use -- upstream's factory imports them by path."""

from __future__ import annotations

import importlib


def lazy_getattr(package: str, names: dict[str, str]):
    def __getattr__(name: str):
        if name in names:
            return getattr(importlib.import_module(f"{package}.{names[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
