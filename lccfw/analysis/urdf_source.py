"""What ``lccfw robots import`` reads from a vendor's robot: xacro expanded, the URDF's kinematic
tree and frames, and the feet and their soles (its meshes: :mod:`lccfw.analysis.urdf_meshes`)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from lccfw.backends import PYBULLET_MAX_JOINTS
from lccfw.core.exceptions import InvalidConfig

__all__ = ["FOOT_TOLERANCE"]

#: a link whose lowest point is within this of the robot's lowest point at the zero pose is a foot [m]
FOOT_TOLERANCE = 0.005
#: the sole is the foot's collision geometry within this of its lowest point, seen from above [m]
SOLE_DEPTH = 0.003


class _UnknownPackage(Exception):
    def __init__(self, package: str) -> None:
        super().__init__(package)
        self.package = package


def _expand_xacro(source: Path, packages: Mapping[str, Path]) -> str:
    """The URDF text of a xacro, with ``$(find pkg)`` resolved from ``packages`` (the pip ``xacro``
    resolves it from a ROS installation, which lccfw does not need)."""
    try:
        import xacro
        from xacro import substitution_args
    except ImportError:
        raise InvalidConfig(f"{source}: expanding a xacro needs the 'xacro' package (pip install xacro)") from None
    import xml.parsers.expat

    def find(package: str) -> str:
        if package not in packages:
            raise _UnknownPackage(package)
        return str(packages[package])

    saved = substitution_args._eval_find, substitution_args._eval_dict.get("find")
    substitution_args._eval_find = find
    substitution_args._eval_dict["find"] = find
    try:
        doc = xacro.process_file(str(source.resolve()))
        return doc.toprettyxml(indent="  ")
    except xml.parsers.expat.ExpatError as exc:
        raise InvalidConfig(f"{source} is not well-formed XML: {exc}") from None
    except Exception as exc:  # xacro wraps everything in XacroException, the cause in .exc
        cause: BaseException | None = exc
        while cause is not None and not isinstance(cause, _UnknownPackage):
            cause = getattr(cause, "exc", None) or cause.__cause__ or cause.__context__
        if isinstance(cause, _UnknownPackage):
            raise InvalidConfig(_unknown_package(source, cause.package, f"in $(find {cause.package})")) from None
        where = xacro.filestack[-1] if getattr(xacro, "filestack", None) else None
        raise InvalidConfig(f"{where or source}: xacro cannot expand it: {' '.join(str(exc).split())}") from None
    finally:
        substitution_args._eval_find = saved[0]
        if saved[1] is not None:
            substitution_args._eval_dict["find"] = saved[1]


def _unknown_package(source: Path, package: str, how: str) -> str:
    return f"{source}: ROS package '{package}' ({how}) is not known: pass --package {package}=DIR (the folder of that package)"


# -- kinematics at the zero pose ---------------------------------------------------------------


def _floats(text: str | None, n: int, default: str) -> np.ndarray:
    values = (text if text is not None else default).split()
    try:
        out = np.array([float(v) for v in values], dtype=float)
    except ValueError:
        out = np.zeros(0)
    return out if out.shape == (n,) and np.all(np.isfinite(out)) else np.full(n, np.nan)


def _transform(origin: ET.Element | None) -> np.ndarray:
    """The 4x4 transform of a URDF ``<origin xyz rpy>`` (rpy: fixed-axis roll, pitch, yaw)."""
    xyz = _floats(origin.get("xyz") if origin is not None else None, 3, "0 0 0")
    r, p, y = _floats(origin.get("rpy") if origin is not None else None, 3, "0 0 0")
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    t = np.eye(4)
    t[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    t[:3, 3] = xyz
    return t


class _Tree:
    """The links and joints of a URDF, as a tree."""

    def __init__(self, source: Path, root: ET.Element) -> None:
        self.source = source
        self.links = {link.get("name", ""): link for link in root.findall("link")}
        self.joints = root.findall("joint")
        self.parent_joint: dict[str, ET.Element] = {}
        self.children: dict[str, list[ET.Element]] = {n: [] for n in self.links}
        for j in self.joints:
            name = j.get("name", "")
            ends = {}
            for end in ("parent", "child"):
                element = j.find(end)
                link = element.get("link") if element is not None else None
                if link not in self.links:
                    given = f"no <{end}>" if element is None else f"<{end} link='{link}'>, which is not a link"
                    raise InvalidConfig(f"{source}: joint '{name}' has {given}")
                ends[end] = link
            if ends["child"] in self.parent_joint:
                raise InvalidConfig(
                    f"{source}: link '{ends['child']}' is the child of two joints ('{self.parent_joint[ends['child']].get('name')}' and '{name}')"
                )
            self.parent_joint[ends["child"]] = j
            self.children[ends["parent"]].append(j)
        roots = [n for n in self.links if n not in self.parent_joint]
        if len(roots) != 1:
            raise InvalidConfig(
                f"{source}: a URDF is one tree of links, but it has {len(roots)} root links ({', '.join(roots) or 'a cycle'})"
            )
        self.root = roots[0]

    def parent(self, link: str) -> str | None:
        j = self.parent_joint.get(link)
        return j.find("parent").get("link") if j is not None else None  # type: ignore[union-attr]

    def ancestors(self, link: str) -> list[str]:
        out = []
        while (link := self.parent(link)) is not None:  # type: ignore[assignment]
            out.append(link)
        return out

    def chain(self, link: str) -> list[ET.Element]:
        """The joints from the root down to ``link``."""
        out = []
        while link in self.parent_joint:
            out.append(self.parent_joint[link])
            link = self.parent(link)  # type: ignore[assignment]
        return out[::-1]

    def world(self) -> dict[str, np.ndarray]:
        """Every link frame in the root frame at the zero pose."""
        frames = {self.root: np.eye(4)}
        todo = [self.root]
        while todo:
            link = todo.pop()
            for j in self.children[link]:
                child = j.find("child").get("link")  # type: ignore[union-attr]
                frames[child] = frames[link] @ _transform(j.find("origin"))
                if not np.all(np.isfinite(frames[child])):
                    origin = j.find("origin")
                    given = " ".join(f"{k}='{v}'" for k, v in (origin.attrib.items() if origin is not None else ()))
                    raise InvalidConfig(
                        f"{self.source}: joint '{j.get('name')}' has <origin {given}>, not three numbers each"
                    )
                todo.append(child)
        return frames

    def subtree(self, link: str) -> list[str]:
        out, todo = [], [link]
        while todo:
            n = todo.pop()
            out.append(n)
            todo += [j.find("child").get("link") for j in self.children[n]]  # type: ignore[union-attr,misc]
        return out


def _mass(link: ET.Element) -> float:
    mass = link.find("inertial/mass")
    try:
        return float(mass.get("value", "0")) if mass is not None else 0.0
    except ValueError:
        return 0.0


def _collision_points(source: Path, link: ET.Element, folder: Path) -> np.ndarray:
    """Points (k, 3) in the link frame that bound the link's collision geometry."""
    pts = []
    name = link.get("name", "")
    for col in link.findall("collision"):
        t = _transform(col.find("origin"))
        geom = col.find("geometry")
        if geom is None or len(geom) == 0:
            continue
        shape = geom[0]
        if shape.tag == "box":
            half = _floats(shape.get("size"), 3, "0 0 0") / 2
            local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        elif shape.tag == "cylinder":
            r, half_length = _floats(shape.get("radius"), 1, "nan")[0], _floats(shape.get("length"), 1, "nan")[0] / 2
            a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
            ring = np.column_stack([r * np.cos(a), r * np.sin(a)])
            local = np.vstack([np.column_stack([ring, np.full(32, z)]) for z in (-half_length, half_length)])
        elif shape.tag == "sphere":
            r = _floats(shape.get("radius"), 1, "nan")[0]
            local = np.vstack([np.eye(3) * r, -np.eye(3) * r])
        elif shape.tag == "mesh":
            import trimesh

            path = folder / shape.get("filename", "")
            try:
                local = np.asarray(trimesh.load(str(path), force="mesh").vertices, dtype=float).reshape(-1, 3)
            except Exception as exc:  # trimesh raises many kinds for a file it cannot parse
                raise InvalidConfig(
                    f"{source}: the mesh of link '{name}' ({path.name}) cannot be read: {type(exc).__name__}: {exc}"
                ) from None
            if not len(local):
                raise InvalidConfig(f"{source}: the mesh of link '{name}' ({path.name}) has no vertices")
            local = local * _floats(shape.get("scale"), 3, "1 1 1")
        else:
            continue
        placed = local @ t[:3, :3].T + t[:3, 3]
        if not np.all(np.isfinite(placed)):
            attrs = " ".join(f"{k}='{v}'" for k, v in shape.attrib.items())
            raise InvalidConfig(
                f"{source}: link '{name}' has a collision <{shape.tag} {attrs}> or <origin> that is not numbers"
            )
        pts.append(placed)
    return np.vstack(pts) if pts else np.zeros((0, 3))


def _feet(tree: _Tree, frames: dict[str, np.ndarray], points: dict[str, np.ndarray], warnings: list[str]) -> list[str]:
    """The lowest links at the zero pose, one per leg (the link nearest the root of each chain of
    low links: a toe below its foot belongs to the foot's leg), in the URDF's order."""
    low = {n: float((p @ frames[n][:3, :3].T + frames[n][:3, 3])[:, 2].min()) for n, p in points.items() if len(p)}
    if not low:
        raise InvalidConfig(
            "the URDF has no <collision> geometry: lccfw needs the feet's collision shapes to find the feet and their soles"
        )
    floor = min(low.values())
    candidates = [n for n, z in low.items() if z <= floor + FOOT_TOLERANCE]
    feet = [n for n in candidates if not any(a in candidates for a in tree.ancestors(n))]
    others = sorted(set(candidates) - set(feet))
    if others:
        warnings.append(
            f"links {', '.join(others)} also reach the floor below their foot: a foot link's children touching the floor count as a fall; check feet"
        )
    if len(feet) != 2:
        warnings.append(
            f"found {len(feet)} feet ({', '.join(feet)}), a biped has two: check feet and the zero pose (legs straight, soles level?)"
        )
    return feet


def _sole(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sole rectangle of a foot in its (level) link frame: the bounds, seen from above, of its
    collision geometry ``pts`` within :data:`SOLE_DEPTH` of its lowest point."""
    bottom = pts[pts[:, 2] <= pts[:, 2].min() + SOLE_DEPTH]
    lo, hi = bottom.min(axis=0), bottom.max(axis=0)
    center = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, pts[:, 2].min()])
    half = np.maximum((hi[:2] - lo[:2]) / 2, 1e-4)
    return center, half


def _prune_frames(source: Path, root: ET.Element, guesses: list[str], warnings: list[str]) -> _Tree:
    """When the URDF has more joints than PyBullet reads (:data:`PYBULLET_MAX_JOINTS`), its frames
    left out: leaf links on fixed joints with no mass, no visual and no collision (sensor and skin
    frames, iCub has 181), which carry nothing for any engine. The tree of what is left."""
    tree = _Tree(source, root)
    if len(tree.joints) <= PYBULLET_MAX_JOINTS:
        return tree
    dropped: list[str] = []
    while True:
        frames = [
            n
            for n, link in tree.links.items()
            if n != tree.root
            and not tree.children[n]
            and tree.parent_joint[n].get("type") == "fixed"
            and _mass(link) == 0
            and link.find("visual") is None
            and link.find("collision") is None
        ]
        if not frames:
            break
        for n in frames:
            root.remove(tree.links[n])
            root.remove(tree.parent_joint[n])
        dropped += frames
        tree = _Tree(source, root)
    if dropped:
        guesses.append(
            f"{len(dropped)} frames left out ({', '.join(dropped[:3])}{', ...' if len(dropped) > 3 else ''}): links on fixed "
            f"joints with no mass and no geometry (sensor frames), because PyBullet reads at most {PYBULLET_MAX_JOINTS} "
            f"joints of a robot and the URDF has {len(tree.joints) + len(dropped)}; they carry nothing for any engine"
        )
    if len(tree.joints) > PYBULLET_MAX_JOINTS:
        warnings.append(
            f"the robot has {len(tree.joints)} joints (fixed ones too), more than the {PYBULLET_MAX_JOINTS} PyBullet reads: "
            "merge or remove fixed links, or use MuJoCo only"
        )
    return tree
