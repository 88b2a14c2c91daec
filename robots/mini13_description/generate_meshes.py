"""Write the meshes of mini13_description/meshes/ (run it after changing a size below).

Each mesh is a box made with trimesh, in its own frame: the link's collision and visual shape,
placed by the URDF's <origin>. ``torso.dae`` is COLLADA in millimetres (``<unit meter="0.001">``),
the form CAD exports take and that MuJoCo cannot read: ``lccfw robots import`` converts it to an
STL in metres. The others are binary STL in metres. Needs ``trimesh`` and ``pycollada``.

    python robots/mini13_description/generate_meshes.py          # rewrite the meshes
    python robots/mini13_description/generate_meshes.py --check  # exit 1 if one is stale
"""

from __future__ import annotations

import logging
import re
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent / "meshes"

#: mesh -> box size (x, y, z) [m], centred in the mesh's own frame
BOXES = {
    "pelvis.stl": (0.07, 0.10, 0.03),
    "torso.dae": (0.07, 0.11, 0.095),
    "thigh.stl": (0.04, 0.04, 0.08),
    "shank.stl": (0.035, 0.035, 0.08),
    "foot.stl": (0.10, 0.05, 0.015),
}


def write(folder: Path) -> None:
    logging.getLogger("trimesh").setLevel(logging.ERROR)  # its vertex-normal fallback without scipy is fine
    for name, size in BOXES.items():
        box = trimesh.creation.box(extents=size)
        if name.endswith(".dae"):
            box.apply_scale(1000.0)  # millimetres, declared by <unit meter="0.001">
            text = trimesh.exchange.dae.export_collada(box).decode()
            text = re.sub(r"<created>.*?</created>", "<created>2026-01-01T00:00:00</created>", text)
            text = re.sub(r"<modified>.*?</modified>", "<modified>2026-01-01T00:00:00</modified>", text)
            text = text.replace(
                "<up_axis>Y_UP</up_axis>", '<unit meter="0.001" name="millimeter"/>\n    <up_axis>Z_UP</up_axis>'
            )
            text = re.sub(
                r'(id|name|url|source|target|symbol|material)="#?[0-9a-f]{32}"',
                lambda m: m.group(0)[: m.group(0).index('"') + 1] + ("#" if '"#' in m.group(0) else "") + 'mat0"',
                text,
            )
            (folder / name).write_text(text)
        else:
            box.export(str(folder / name))


def vertices(path: Path) -> np.ndarray:
    mesh = trimesh.load(str(path), force="mesh")
    return np.unique(np.round(np.asarray(mesh.vertices), 9), axis=0)


if __name__ == "__main__":
    if sys.argv[1:] == ["--check"]:
        with tempfile.TemporaryDirectory() as tmp:
            write(Path(tmp))
            stale = [
                n
                for n in BOXES
                if not (HERE / n).is_file() or not np.array_equal(vertices(Path(tmp) / n), vertices(HERE / n))
            ]
        if stale:
            print(f"stale meshes: {', '.join(stale)} (run python {Path(__file__).name})")
            sys.exit(1)
    else:
        write(HERE)
