"""Fixtures of the mesh tests: tiny meshes made in code, a STEP writer, real-data paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "mesh"
REAL = Path("/work/shared/data/real")


def step_box_text(lo=(0.0, 0.0, 0.0), size=(30.0, 20.0, 10.0), unit: str = "mm") -> str:
    """ISO 10303-21 (AP214) text of one axis-aligned box solid: min corner ``lo``, ``size``.

    unit: the file's length unit, "mm", "cm" or "m" (values are written in that unit).
    """
    lo = np.asarray(lo, float)
    size = np.asarray(size, float)
    ents: list[str] = []

    def add(s: str) -> str:
        ents.append(s)
        return f"#{len(ents)}"

    def num(x: float) -> str:  # a STEP real always has a decimal point
        s = repr(float(x))
        return f"{float(x):.15E}" if "e" in s else s

    def pt(p) -> str:
        return add(f"CARTESIAN_POINT('',({num(p[0])},{num(p[1])},{num(p[2])}))")

    def dr(d) -> str:
        return add(f"DIRECTION('',({num(d[0])},{num(d[1])},{num(d[2])}))")

    corners = [lo + size * np.array([i & 1, (i >> 1) & 1, (i >> 2) & 1]) for i in range(8)]
    verts = [add(f"VERTEX_POINT('',{pt(c)})") for c in corners]
    edges = {}
    for i in range(8):
        for b in range(3):
            j = i | (1 << b)
            if j != i:
                d = corners[j] - corners[i]
                length = float(np.linalg.norm(d))
                vec = add(f"VECTOR('',{dr(d / length)},{num(length)})")
                line = add(f"LINE('',{pt(corners[i])},{vec})")
                edges[(i, j)] = add(f"EDGE_CURVE('',{verts[i]},{verts[j]},{line},.T.)")
    faces = []
    mid = lo + size / 2
    for axis in range(3):
        o = [a for a in range(3) if a != axis]
        for side in (0, 1):
            idx = [i for i in range(8) if ((i >> axis) & 1) == side]
            cyc = sorted(idx, key=lambda i: np.arctan2(corners[i][o[1]] - mid[o[1]], corners[i][o[0]] - mid[o[0]]))
            normal = np.zeros(3)
            normal[axis] = 1.0 if side else -1.0
            p = [corners[i] for i in cyc]
            if np.dot(np.cross(p[1] - p[0], p[2] - p[1]), normal) < 0:
                cyc = cyc[::-1]
            oriented = []
            for k in range(4):
                a, b = cyc[k], cyc[(k + 1) % 4]
                if (a, b) in edges:
                    oriented.append(add(f"ORIENTED_EDGE('',*,*,{edges[(a, b)]},.T.)"))
                else:
                    oriented.append(add(f"ORIENTED_EDGE('',*,*,{edges[(b, a)]},.F.)"))
            loop = add(f"EDGE_LOOP('',({','.join(oriented)}))")
            bound = add(f"FACE_OUTER_BOUND('',{loop},.T.)")
            ref = np.zeros(3)
            ref[o[0]] = 1.0
            place = add(f"AXIS2_PLACEMENT_3D('',{pt(corners[cyc[0]])},{dr(normal)},{dr(ref)})")
            plane = add(f"PLANE('',{place})")
            faces.append(add(f"ADVANCED_FACE('',({bound}),{plane},.T.)"))
    shell = add(f"CLOSED_SHELL('',({','.join(faces)}))")
    brep = add(f"MANIFOLD_SOLID_BREP('box',{shell})")
    origin = add(f"AXIS2_PLACEMENT_3D('',{pt((0, 0, 0))},{dr((0, 0, 1))},{dr((1, 0, 0))})")
    prefix = {"mm": ".MILLI.", "cm": ".CENTI.", "m": "$"}[unit]
    lu = add(f"( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT({prefix},.METRE.) )")
    au = add("( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) )")
    su = add("( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() )")
    unc = add(f"UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(1.E-07),{lu},'distance_accuracy_value','confusion accuracy')")
    ctx = add(
        f"( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT(({unc})) "
        f"GLOBAL_UNIT_ASSIGNED_CONTEXT(({lu},{au},{su})) REPRESENTATION_CONTEXT('','3D') )"
    )
    rep = add(f"ADVANCED_BREP_SHAPE_REPRESENTATION('',({origin},{brep}),{ctx})")
    app = add("APPLICATION_CONTEXT('core data for automotive mechanical design processes')")
    add(f"APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,{app})")
    pctx = add(f"PRODUCT_CONTEXT('',{app},'mechanical')")
    prod = add(f"PRODUCT('box','box','',({pctx}))")
    pdf = add(f"PRODUCT_DEFINITION_FORMATION('','',{prod})")
    pdctx = add(f"PRODUCT_DEFINITION_CONTEXT('part definition',{app},'design')")
    pd = add(f"PRODUCT_DEFINITION('design','',{pdf},{pdctx})")
    pds = add(f"PRODUCT_DEFINITION_SHAPE('','',{pd})")
    add(f"SHAPE_DEFINITION_REPRESENTATION({pds},{rep})")
    head = (
        "ISO-10303-21;\nHEADER;\n"
        "/* axis-aligned box, written by step_box_text() in tests/mesh/conftest.py */\n"
        "FILE_DESCRIPTION(('box'),'2;1');\n"
        "FILE_NAME('box.step','2024-01-01T00:00:00',(''),(''),'','','');\n"
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\nDATA;\n"
    )
    body = "".join(f"#{i + 1}={e};\n" for i, e in enumerate(ents))
    return head + body + "ENDSEC;\nEND-ISO-10303-21;\n"


@pytest.fixture
def make_step_box():
    """The ``step_box_text`` function."""
    return step_box_text


@pytest.fixture
def step_box_path() -> Path:
    """Shipped STEP AP214 box: min corner (-5, 0, 2) mm, size (30, 20, 10) mm."""
    return DATA / "box_30x20x10_mm.step"


def real_path(*parts: str) -> Path:
    p = REAL.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real data not available: {p}")
    return p


@pytest.fixture
def real():
    """``real("meshes", "ycbv", "obj_000001.ply")`` -> path, or skip when missing."""
    return real_path
