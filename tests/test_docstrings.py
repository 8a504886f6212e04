"""The public API is documented in numpydoc: every function a module lists in ``__all__`` has a
docstring whose Parameters section names exactly its parameters (numpydoc's own validator)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import zebra_gis

validate = pytest.importorskip("numpydoc.validate").validate

#: numpydoc checks enforced: no docstring (GL08), parameters undocumented (PR01) or unknown (PR02)
CHECKS = ("GL08", "PR01", "PR02")


def _public_functions() -> list[str]:
    import importlib.util

    names = []
    has_torch = importlib.util.find_spec("torch") is not None
    for info in pkgutil.walk_packages(zebra_gis.__path__, "zebra_gis."):
        if info.name.startswith("zebra_gis.training") and not has_torch:
            continue  # the [train] extra's modules need torch; the others are checked all the same
        mod = importlib.import_module(info.name)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name, None)
            if (inspect.isfunction(obj) and obj.__module__ == mod.__name__) or (
                    inspect.isclass(obj) and obj.__module__ == mod.__name__):
                names.append(f"{mod.__name__}.{name}")
    return sorted(set(names))


def _problems(qualname: str) -> list[str]:
    obj = importlib.import_module(qualname.rsplit(".", 1)[0])
    target = getattr(obj, qualname.rsplit(".", 1)[1])
    # a class: its docstring (dataclass fields are documented as Attributes, not Parameters)
    checks = ("GL08",) if inspect.isclass(target) else CHECKS
    return [f"{code} {msg}" for code, msg in validate(qualname)["errors"] if code in checks]


def test_every_public_function_documents_its_parameters():
    names = _public_functions()
    assert len(names) > 120  # the walk found the package
    bad = {n: p for n in names if (p := _problems(n))}
    assert not bad, "\n".join(f"{n}: {'; '.join(p)}" for n, p in bad.items())
