"""API reference pages from docstrings: ``python -m treesph._apidoc`` writes docs/api/*.md.

One page per public module (its docstring, then every name in ``__all__`` with its signature and
docstring), and docs/api/index.md listing them. A test checks the pages are current, as for
docs/parameters.md; the MkDocs site (mkdocs.yml, ``mkdocs build``) includes them.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from pathlib import Path

#: the public modules, in the order of the index
MODULES = (
    "treesph.gravity", "treesph.hydro", "treesph.hydro.eos", "treesph.kernels",
    "treesph.integrator", "treesph.simulation", "treesph.external", "treesph.particles",
    "treesph.ics", "treesph.exact", "treesph.io", "treesph.render", "treesph.track",
    "treesph.units", "treesph.config", "treesph.nbody", "treesph.plots", "treesph.profiles",
    "treesph.movie", "treesph.cosmology", "treesph.comoving", "treesph.power_spectrum",
    "treesph.periodic", "treesph.sinks",
)


def _doc(obj) -> str:
    return inspect.cleandoc(obj.__doc__) if obj.__doc__ else "(no docstring)"


def _signature(name, obj) -> str:
    try:
        return f"{name}{inspect.signature(obj)}"
    except (TypeError, ValueError):
        return name


def module_page(modname: str) -> str:
    mod = importlib.import_module(modname)
    lines = [f"# `{modname}`", "", _doc(mod), ""]
    for name in getattr(mod, "__all__", ()):
        obj = getattr(mod, name, None)
        if obj is None:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj) or callable(obj):
            kind = "class" if inspect.isclass(obj) else "function"
            lines += [f"## `{name}`", "", f"{kind} `{_signature(name, obj)}`", "", "```text",
                      _doc(obj), "```", ""]
            if inspect.isclass(obj):
                for mname, m in inspect.getmembers(obj):
                    if mname.startswith("_") or not (inspect.isfunction(m) or
                                                     isinstance(m, property)):
                        continue
                    if mname not in obj.__dict__:
                        continue  # inherited
                    sig = mname if isinstance(m, property) else _signature(mname, m)
                    lines += [f"### `{name}.{sig}`", "", "```text", _doc(m), "```", ""]
        elif isinstance(obj, (bool, int, float, str)):
            lines += [f"## `{name}`", "", f"`{name} = {obj!r}`", ""]
        else:  # tables: the type only (their reprs hold memory addresses)
            lines += [f"## `{name}`", "", f"`{name}`: {type(obj).__name__}", ""]
    return "\n".join(lines).rstrip() + "\n"


def pages() -> dict[str, str]:
    """{file name: text} of every API page and the index."""
    out = {}
    index = ["# API reference", "", "Generated from the docstrings by `python -m "
             "treesph._apidoc` (do not edit by hand).", ""]
    for m in MODULES:
        fname = f"{m}.md"
        out[fname] = module_page(m)
        first = _doc(importlib.import_module(m)).splitlines()[0]
        index.append(f"- [`{m}`]({fname}) — {first}")
    out["index.md"] = "\n".join(index) + "\n"
    return out


def write(folder) -> list[Path]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in pages().items():
        p = folder / name
        p.write_text(text, encoding="utf-8")
        written.append(p)
    return written


if __name__ == "__main__":
    root = Path(__file__).resolve().parent.parent
    for p in write(sys.argv[1] if len(sys.argv) > 1 else root / "docs" / "api"):
        print(p)
