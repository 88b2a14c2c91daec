"""The meshes of a vendor's robot for ``lccfw robots import``: every ``<mesh filename>`` resolved
(``package://``, ``file://``, relative), found (a file whose name differs only in case is used, with a
warning: packages made on case-insensitive file systems often name their meshes that way), copied
into the robot folder, or converted there when an engine cannot read it: DAE and other formats to
STL (MuJoCo's URDF compiler reads STL and OBJ only), an ASCII STL to a binary one (MuJoCo reads
binary STL only; PyBullet loads an ASCII STL as a 1 mm box without an error, measured)."""

from __future__ import annotations

import os
import re
import shutil
import struct
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lccfw.analysis.urdf_source import _floats, _unknown_package
from lccfw.core.exceptions import InvalidConfig

__all__ = ["MESH_FORMATS"]

#: mesh formats every engine and Pinocchio read as they are (MuJoCo's URDF compiler reads STL and
#: OBJ, not DAE; PyBullet reads STL, OBJ and DAE); any other format is converted to STL, and so is an
#: ASCII STL (MuJoCo: "number of faces should be between 1 and 200000 ... perhaps this is an ASCII file")
MESH_FORMATS = (".stl", ".obj")
#: the most triangles MuJoCo reads from an STL ("number of faces should be between 1 and 200000");
#: a mesh with more becomes an OBJ, which MuJoCo, PyBullet and Pinocchio read at any size (measured
#: with 327680 triangles)
MAX_STL_FACES = 200_000


def _resolve(source: Path, filename: str, packages: Mapping[str, Path]) -> Path:
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://") :].partition("/")
        if package not in packages:
            raise InvalidConfig(_unknown_package(source, package, f"in the mesh '{filename}'"))
        return packages[package] / rest
    if filename.startswith("file://"):
        return Path(filename[len("file://") :])
    if "://" in filename:
        raise InvalidConfig(
            f"{source}: mesh '{filename}' has a scheme lccfw cannot resolve (package://, file:// or a path)"
        )
    path = Path(filename)
    return path if path.is_absolute() else source.resolve().parent / path


def _case_matches(path: Path) -> list[Path]:
    """The existing files whose path differs from ``path`` only in the case of its letters (a
    component that exists as written is taken as written)."""
    found = [Path(path.anchor or ".")]
    for part in path.parts[1:] if path.anchor else path.parts:
        nxt = []
        for folder in found:
            if (folder / part).exists():
                nxt.append(folder / part)
                continue
            try:
                names = os.listdir(folder)
            except OSError:
                continue
            nxt += [folder / n for n in sorted(names) if n.lower() == part.lower()]
        found = nxt
    return [p for p in found if p.is_file()]


def _binary_stl_faces(path: Path) -> int | None:
    """The triangles of a binary STL file, None for an ASCII one: a binary STL is 84 bytes plus 50
    per triangle (its header may begin with ``solid`` too, as SolidWorks writes it)."""
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(84)
    if len(head) == 84 and 84 + 50 * (n := struct.unpack("<I", head[80:84])[0]) == size:
        return n
    return None if head.lstrip()[:5].lower() == b"solid" else 0


def _copy_meshes(
    source: Path, root: ET.Element, folder: Path, packages: Mapping[str, Path], warnings: list[str]
) -> list[str]:
    """Every ``<mesh>`` copied (or converted) into ``folder/meshes/``, its filename rewritten; one
    line per mesh. A mesh found only under another case is used and said in ``warnings``; every
    mesh not found at all is named in one :class:`InvalidConfig`."""
    done: dict[Path, str] = {}
    lines: list[str] = []
    missing: list[str] = []
    recased: list[str] = []
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename", "")
        path = _resolve(source, filename, packages).resolve()
        if path not in done:
            found = path
            if not path.is_file():
                matches = _case_matches(path)
                if len(matches) != 1:
                    also = f"; {', '.join(map(str, matches))} differ only in case" if matches else ""
                    missing.append(f"mesh '{filename}' not found (looked for {path}{also})")
                    done[path] = filename
                    continue
                found = matches[0]
                recased.append(f"{path.name} -> {found.name}" if path.parent == found.parent else f"{path} -> {found}")
            suffix = found.suffix.lower()
            faces = _binary_stl_faces(found) if suffix == ".stl" else 0
            case = f", found as {found.name}" if found != path else ""
            if suffix in MESH_FORMATS and faces is not None and faces <= MAX_STL_FACES:
                relative = _target(found.stem, suffix, done)
                (folder / "meshes").mkdir(exist_ok=True)
                shutil.copyfile(found, folder / relative)
                lines.append(f"{filename} -> {relative} (copied{case})")
            else:
                loaded, scale = _load_mesh(source, filename, found)
                relative = _target(found.stem, ".obj" if len(loaded.faces) > MAX_STL_FACES else ".stl", done)
                (folder / "meshes").mkdir(exist_ok=True)
                loaded.export(str(folder / relative))
                kind = "ASCII STL" if faces is None else suffix[1:].upper()
                why = (
                    f", {len(loaded.faces)} triangles: MuJoCo reads at most {MAX_STL_FACES} from an STL"
                    if relative.endswith(".obj")
                    else ""
                )
                lines.append(
                    f"{filename} -> {relative} (converted from {kind}"
                    + (f", unit {scale:g} m" if scale != 1 else "")
                    + f"{why}{case})"
                )
            done[path] = relative
        mesh.set("filename", done[path])
    if len(missing) == 1:
        raise InvalidConfig(f"{source}: {missing[0]}")
    if missing:
        raise InvalidConfig(f"{source}: {len(missing)} meshes not found:\n" + "\n".join(f"  {m}" for m in missing))
    if recased:
        warnings.append(
            f"{len(recased)} mesh file(s) differ from their names in the URDF only in case (a package made on a "
            f"case-insensitive file system): used them ({', '.join(recased)}); check that they are the right files"
        )
    return lines


def _target(stem: str, suffix: str, done: dict[Path, str]) -> str:
    """``meshes/<stem><suffix>``, numbered if another mesh took that name."""
    stem, k = re.sub(r"[^A-Za-z0-9_.-]+", "_", stem), 1
    relative = f"meshes/{stem}{suffix}"
    while relative in done.values():
        k += 1
        relative = f"meshes/{stem}_{k}{suffix}"
    return relative


def _load_mesh(source: Path, filename: str, path: Path) -> tuple[Any, float]:
    """``path`` as one trimesh mesh (every node of a scene, with its transform), scaled by the
    factor its COLLADA ``<unit meter>`` applies, as PyBullet applies it (the ``<up_axis>`` is
    ignored: PyBullet ignores it too, measured); and that factor."""
    import logging

    kind = "ASCII STL" if path.suffix.lower() == ".stl" else path.suffix[1:].upper()
    try:
        import trimesh
    except ImportError:
        raise InvalidConfig(
            f"{source}: mesh '{filename}' is {kind}, which MuJoCo cannot read; converting it needs 'trimesh' (pip install trimesh pycollada)"
        ) from None
    scale = 1.0
    if path.suffix.lower() == ".dae":
        try:
            unit = next(
                (e for e in ET.parse(path).getroot().iter() if e.tag.endswith("}unit") or e.tag == "unit"), None
            )
        except ET.ParseError as exc:
            raise InvalidConfig(
                f"{path} (mesh '{filename}' of {source.name}) is not well-formed COLLADA XML: {exc}"
            ) from None
        if unit is not None and unit.get("meter"):
            scale = float(_floats(unit.get("meter"), 1, "nan")[0])
            if not scale > 0:
                raise InvalidConfig(
                    f"{path} (mesh '{filename}' of {source.name}) has <unit meter='{unit.get('meter')}'>, not a number > 0"
                )
    log = logging.getLogger("trimesh")
    level = log.level
    log.setLevel(logging.ERROR)  # its warnings (e.g. a vertex-normal fallback without scipy) are not the user's concern
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many kinds (ValueError, KeyError, its loaders' own)
        raise InvalidConfig(
            f"{path} (mesh '{filename}' of {source.name}) cannot be read as a mesh: {type(exc).__name__}: {exc}"
        ) from None
    finally:
        log.setLevel(level)
    if not hasattr(mesh, "vertices") or len(mesh.vertices) == 0 or len(getattr(mesh, "faces", ())) == 0:
        raise InvalidConfig(f"{path} (mesh '{filename}' of {source.name}) has no triangles")
    if scale != 1.0:
        mesh.apply_scale(scale)
    return mesh, scale
