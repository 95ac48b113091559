"""Build the RoomRecon extension: one zip per platform, each carrying the wheels it needs.

    python batch/build_extension.py [--platforms linux-x64 windows-x64 ...] [--out dist]

Blender installs an extension's wheels and resolves nothing, so each zip carries the whole
dependency closure of the add-on's packages (pinned in requirements.txt), less what Blender
bundles and what the add-on never imports. The wheels are downloaded here, at build time,
unmodified from the package index; nothing is downloaded when the add-on runs.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parent.parent
BLENDER_EXT = (Path(sysconfig.get_paths()["purelib"]) / "bpy" / "5.0" / "scripts" / "addons_core"
               / "bl_pkg" / "cli" / "blender_ext.py")
BLENDER_PYTHON = "3.11"

#: What the add-on imports at run time; their versions come from requirements.txt.
ADDON_PACKAGES = ("opencv-python-headless", "open3d", "pyfqmr", "scipy", "threadpoolctl",
                  "scikit-image", "onnxruntime")

#: What Blender's own Python already holds (Blender 4.2-5.0); a second copy would shadow it.
BLENDER_BUNDLED = frozenset(("numpy", "requests", "urllib3", "idna", "certifi",
                             "charset-normalizer", "zstandard", "cython"))

#: Declared requirements that neither `import` of the parent nor any RoomRecon step loads
#: (measured by importing each package and running the pipeline from the installed zip):
#: open3d's Jupyter widgets and web-visualiser command line, and the Python tools of
#: onnxruntime (quantisation, transformer optimisation) that InferenceSession never touches.
NEVER_IMPORTED = frozenset((
    ("open3d", "ipywidgets"), ("open3d", "nbformat"), ("open3d", "configargparse"),
    ("onnxruntime", "sympy"), ("onnxruntime", "coloredlogs"), ("onnxruntime", "flatbuffers"),
    ("onnxruntime", "protobuf"),
))


@dataclass(frozen=True)
class Platform:
    """A Blender platform: the wheel tags pip may take for it and its environment markers."""

    name: str
    wheel_tags: tuple[str, ...]
    markers: dict
    #: Packages replaced by a smaller build of the same code on this platform.
    substitutes: tuple[tuple[str, str], ...] = ()


_LINUX_TAGS = tuple(f"manylinux_2_{minor}_x86_64" for minor in range(35, 16, -1)) + (
    "manylinux2014_x86_64", "linux_x86_64")
PLATFORMS = {
    # open3d's Linux wheel is its CUDA build (907 MB installed); open3d-cpu is the same code
    # without CUDA (a 105 MB wheel), and RoomRecon runs on the CPU.
    "linux-x64": Platform("linux-x64", _LINUX_TAGS,
                          {"sys_platform": "linux", "platform_system": "Linux",
                           "platform_machine": "x86_64", "os_name": "posix"},
                          substitutes=(("open3d", "open3d-cpu"),)),
    "windows-x64": Platform("windows-x64", ("win_amd64",),
                            {"sys_platform": "win32", "platform_system": "Windows",
                             "platform_machine": "AMD64", "os_name": "nt"}),
    "macos-arm64": Platform("macos-arm64", ("macosx_14_0_arm64",),
                            {"sys_platform": "darwin", "platform_system": "Darwin",
                             "platform_machine": "arm64", "os_name": "posix"}),
    "macos-x64": Platform("macos-x64", ("macosx_14_0_x86_64",),
                          {"sys_platform": "darwin", "platform_system": "Darwin",
                           "platform_machine": "x86_64", "os_name": "posix"}),
}


class BuildError(Exception):
    """The extension cannot be built; the message says why."""


@dataclass(frozen=True)
class Wheel:
    """A downloaded wheel: its distribution, version, file and declared requirements."""

    name: str
    version: str
    path: Path
    requires: tuple[str, ...]

    @property
    def is_pure(self) -> bool:
        """Whether it installs on every platform (the `none-any` tag)."""
        return self.path.name.endswith("-none-any.whl")


def pinned_versions(requirements: Path) -> dict[str, str]:
    """`name==version` lines of a requirements file, by canonical name."""
    pins = {}
    for line in requirements.read_text().splitlines():
        match = re.match(r"^\s*([A-Za-z0-9_.\-]+)\s*==\s*([^\s;#]+)", line)
        if match:
            pins[canonicalize_name(match.group(1))] = match.group(2)
    return pins


def platform_requirements(platform: Platform, pins: dict[str, str]) -> list[str]:
    """The pinned packages to resolve for `platform`, Blender's numpy among them."""
    substitutes = dict(platform.substitutes)
    missing = [name for name in ADDON_PACKAGES + ("numpy",) if name not in pins]
    if missing:
        raise BuildError(f"requirements.txt pins no version of {', '.join(missing)}")
    return [f"{substitutes.get(name, name)}=={pins[name]}"
            for name in ADDON_PACKAGES + ("numpy",)]


def download_wheels(platform: Platform, requirements: list[str], folder: Path) -> None:
    """Resolve and download the whole closure of `requirements` as wheels for `platform`."""
    folder.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:",
               "--python-version", BLENDER_PYTHON, "--implementation", "cp",
               "--abi", "cp" + BLENDER_PYTHON.replace(".", ""), "--dest", str(folder)]
    for tag in platform.wheel_tags:
        command += ["--platform", tag]
    result = subprocess.run(command + requirements, capture_output=True, text=True)
    if result.returncode != 0:
        errors = [line for line in result.stderr.splitlines() if line.startswith("ERROR")]
        raise BuildError(f"{platform.name}: no wheels: {' '.join(errors) or result.stderr}")


def read_wheels(folder: Path) -> dict[str, Wheel]:
    """The wheels in `folder` by canonical distribution name, with their Requires-Dist."""
    wheels = {}
    for path in sorted(folder.glob("*.whl")):
        name, version = path.name.split("-")[:2]
        with zipfile.ZipFile(path) as archive:
            metadata = next(entry for entry in archive.namelist()
                            if entry.endswith(".dist-info/METADATA"))
            text = archive.read(metadata).decode("utf-8", errors="replace")
        requires = tuple(line.split(":", 1)[1].strip() for line in text.splitlines()
                         if line.startswith("Requires-Dist:"))
        wheels[canonicalize_name(name)] = Wheel(canonicalize_name(name), version, path, requires)
    return wheels


def needed_wheels(platform: Platform, roots: list[str], wheels: dict[str, Wheel]) -> list[Wheel]:
    """The closure of `roots` over the wheels' requirements under `platform`'s markers, less
    what Blender bundles and the requirements that are never imported."""
    originals = {new: old for old, new in platform.substitutes}
    environment = dict(platform.markers, python_version=BLENDER_PYTHON,
                       python_full_version=BLENDER_PYTHON + ".0",
                       implementation_name="cpython", platform_python_implementation="CPython",
                       extra="")
    needed, pending = {}, [canonicalize_name(Requirement(root).name) for root in roots]
    while pending:
        name = pending.pop()
        if name in needed or name in BLENDER_BUNDLED:
            continue
        if name not in wheels:
            raise BuildError(f"{platform.name}: pip downloaded no wheel of {name}")
        needed[name] = wheels[name]
        for text in wheels[name].requires:
            requirement = Requirement(text)
            child = canonicalize_name(requirement.name)
            if requirement.marker and not requirement.marker.evaluate(environment):
                continue
            if (originals.get(name, name), child) not in NEVER_IMPORTED:
                pending.append(child)
    return sorted(needed.values(), key=lambda wheel: wheel.name)


def check_pure_wheels_agree(chosen: dict[str, list[Wheel]]) -> None:
    """Refuse two versions of one pure wheel: every platform's zip would install both."""
    versions: dict[str, set[str]] = {}
    for wheels in chosen.values():
        for wheel in wheels:
            if wheel.is_pure:
                versions.setdefault(wheel.name, set()).add(wheel.version)
    clashes = {name: found for name, found in versions.items() if len(found) > 1}
    if clashes:
        raise BuildError(f"platforms resolved different versions of {clashes}: pin them in "
                         "requirements.txt")


def manifest_with_wheels(manifest: str, platforms: list[str], wheel_files: list[str]) -> str:
    """The manifest with `platforms` and `wheels` added before its first table."""
    def toml_list(items: list[str]) -> str:
        return "[\n" + "".join(f'  "{item}",\n' for item in items) + "]"

    generated = (f"platforms = {toml_list(platforms)}\n"
                 f"wheels = {toml_list([f'./wheels/{name}' for name in wheel_files])}\n\n")
    first_table = re.search(r"^\[", manifest, flags=re.MULTILINE)
    cut = first_table.start() if first_table else len(manifest)
    return manifest[:cut] + generated + manifest[cut:]


def stage_source(staging: Path, platforms: list[str], wheels: list[Wheel]) -> None:
    """The add-on's files, the generated manifest and the wheels, in a fresh folder."""
    if staging.exists():
        shutil.rmtree(staging)
    shutil.copytree(REPO / "roomrecon_addon", staging / "roomrecon_addon",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(REPO / "__init__.py", staging / "__init__.py")
    (staging / "wheels").mkdir()
    for wheel in wheels:
        target = staging / "wheels" / wheel.path.name
        if not target.exists():
            try:
                os.link(wheel.path, target)
            except OSError:
                shutil.copy2(wheel.path, target)
    names = sorted({wheel.path.name for wheel in wheels})
    manifest = (REPO / "blender_manifest.toml").read_text()
    (staging / "blender_manifest.toml").write_text(manifest_with_wheels(manifest, platforms, names))


def run_blender_ext(*arguments: str) -> str:
    """Run Blender's extension tool; its output, or a BuildError with it."""
    result = subprocess.run([sys.executable, str(BLENDER_EXT), *arguments],
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise BuildError(f"blender_ext.py {arguments[0]} failed: {result.stdout}{result.stderr}")
    return result.stdout


def build(platform_names: list[str], out: Path, cache: Path) -> dict[str, Path]:
    """Download, stage and build one zip per platform that has wheels; the zips by platform."""
    pins = pinned_versions(REPO / "requirements.txt")
    chosen: dict[str, list[Wheel]] = {}
    for name in platform_names:
        platform = PLATFORMS[name]
        folder = cache / "wheels" / name
        requirements = platform_requirements(platform, pins)
        try:
            download_wheels(platform, requirements, folder)
        except BuildError as error:
            print(f"skipped {error}", flush=True)
            continue
        chosen[name] = needed_wheels(platform, requirements, read_wheels(folder))
    if not chosen:
        raise BuildError("no platform has wheels for every package")
    check_pure_wheels_agree(chosen)
    staging = cache / "source"
    stage_source(staging, list(chosen), [wheel for wheels in chosen.values() for wheel in wheels])
    out.mkdir(parents=True, exist_ok=True)
    for name in chosen:
        for old in out.glob(f"roomrecon-*-{name.replace('-', '_')}.zip"):
            old.unlink()
    run_blender_ext("build", "--source-dir", str(staging), "--output-dir", str(out),
                    "--split-platforms")
    zips = {}
    for name in chosen:
        [path] = out.glob(f"roomrecon-*-{name.replace('-', '_')}.zip")
        run_blender_ext("validate", str(path))
        zips[name] = path
        size = path.stat().st_size / 1e6
        print(f"{path.name}: {size:.0f} MB, {len(chosen[name])} wheels", flush=True)
    return zips


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="batch/build_extension.py", description=__doc__.split(
        "\n")[0], allow_abbrev=False)
    parser.add_argument("--platforms", nargs="+", choices=list(PLATFORMS),
                        default=list(PLATFORMS), help="platforms to build (default: all)")
    parser.add_argument("--out", type=Path, default=REPO / "dist", help="where the zips go")
    parser.add_argument("--cache", type=Path, default=REPO / ".cache" / "extension",
                        help="downloaded wheels and the staged source")
    args = parser.parse_args(argv)
    try:
        build(args.platforms, args.out, args.cache)
    except BuildError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
