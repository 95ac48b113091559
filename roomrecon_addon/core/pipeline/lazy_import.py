"""Heavy modules imported when a step first uses them, so that enabling the add-on is quick.

`cv2 = lazy_module("cv2", "opencv-python-headless")` binds a stand-in. Its first attribute
read imports the real module, or raises MissingDependencyError naming the package to
install; each attribute is then kept on the stand-in, so later reads cost a dict look-up.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import MissingDependencyError


class LazyModule:
    """A module that is imported on first use."""

    def __init__(self, name: str, package: str) -> None:
        self.__dict__["_name"] = name
        self.__dict__["_package"] = package

    def __getattr__(self, attribute: str):
        value = getattr(self._module(), attribute)
        self.__dict__[attribute] = value
        return value

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}>"

    def _module(self) -> ModuleType:
        try:
            return importlib.import_module(self._name)
        except ImportError as error:
            raise MissingDependencyError(
                f"{self._name} is not installed ({error}): install {self._package}, or "
                "reinstall the RoomRecon extension, which bundles it") from None


def lazy_module(name: str, package: str) -> LazyModule:
    """A stand-in for module `name`, imported when first used; `package` is what to install."""
    return LazyModule(name, package)
