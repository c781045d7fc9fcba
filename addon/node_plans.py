"""Node-tree plans for the superposition preview and fixture emission (pure, no bpy).

A plan is plain data (nodes with their settings, and links) that ``addon/preview.py``
turns into a real Blender node tree. Keeping it pure lets the tests evaluate a plan with
NumPy (:func:`evaluate`) and check it computes the paper's superposition (section 4.3):

    E(x, t) = sum_n  u_n(t) (.) L_n(x)  +  w_day(t) * L_day(t)(x)

``L_n`` is fixture n's lightmap at full white (channel k = the LED's channel k), ``u_n(t)``
its RGB command at frame t (``(.)`` is per-channel), ``L_day(t)`` the daylight lightmap of
the frame's time and ``w_day`` 1 where daylight is on. Lightmap values are ``E/pi``
(irradiance over pi) from Cycles DIFFUSE bakes, so a Lambertian surface of albedo ``rho``
has radiance ``rho (.) E``: the preview material emits exactly that.

Weights are read from scene custom properties by Attribute nodes of type VIEW_LAYER
(the names from :func:`logic.scene_prop_names`); ``simulate`` keyframes those properties,
so scrubbing the timeline re-weights the lightmaps with no Python running per frame. The
fixture lightmaps share one tiled image (:class:`StackLayout`, for EEVEE's sampler limit);
the daylight texture shows one image whose pixels ``handlers.py`` swaps on frame change.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .logic import DAYLIGHT_PROP

GROUP_NAME = "Lightloop Superposition"
DAY_IMAGE = "Lightloop daylight"
STACK_IMAGE = "Lightloop lightmaps"
GROUP_OUTPUT = "Irradiance"


@dataclass
class Node:
    name: str
    type: str                      # bpy node type idname
    settings: dict[str, Any] = field(default_factory=dict)   # attributes to set
    inputs: dict[str, Any] = field(default_factory=dict)     # default values by socket index/name


@dataclass
class Plan:
    nodes: list[Node]
    links: list[tuple[str, Any, str, Any]]   # (from_node, from_socket, to_node, to_socket)
    output: tuple[str, Any]                  # the node/socket feeding the group output

    def node(self, name: str) -> Node:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)


# ShaderNodeMix (data_type RGBA) socket indices: inputs 0 = Factor, 6 = A, 7 = B; output 2.
MIX_A, MIX_B, MIX_OUT = 6, 7, 2
MAX_TEXTURE = 16384          # Blender/GPU limit on an image side


# ---------------------------------------------------------------------------------------
# the lightmap stack: all fixture lightmaps in one image
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StackLayout:
    """Fixture lightmaps (each R x R) tiled in one image, each tile padded by one texel.

    EEVEE binds one sampler per *image* and a fragment shader gets only ~16-32 of them
    (measured: 40 distinct images fail with "too many samplers", 40 nodes on one image
    work), so the preview samples one stack image N times instead of N images. Tile ``i``
    sits at column ``i % cols``, row ``i // cols`` (rows counted from the bottom, as
    Blender stores pixels); its interior starts at texel ``(x0, y0) = (col (R+2) + 1,
    row (R+2) + 1)``. Atlas UV ``(u, v)`` in [0, 1]^2 maps to stack UV
    ``((x0 + u R) / W, (y0 + v R) / H)``: texel centres land on texel centres, and the
    replicated one-texel border makes linear filtering behave like EXTEND at tile edges.
    """

    n: int
    R: int
    cols: int
    rows: int

    @property
    def width(self) -> int:
        return self.cols * (self.R + 2)

    @property
    def height(self) -> int:
        return self.rows * (self.R + 2)

    def origin(self, i: int) -> tuple[int, int]:
        return (i % self.cols) * (self.R + 2) + 1, (i // self.cols) * (self.R + 2) + 1

    def uv_transform(self, i: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """``(scale, offset)`` with stack_uv = uv * scale + offset."""
        x0, y0 = self.origin(i)
        return (self.R / self.width, self.R / self.height), (x0 / self.width, y0 / self.height)


def stack_layout(n: int, R: int, max_size: int = MAX_TEXTURE) -> StackLayout:
    """A near-square grid for ``n`` tiles of ``R`` texels; ValueError when it cannot fit."""
    if n < 1 or R < 1:
        raise ValueError(f"need at least one lightmap of at least one texel, got n={n}, R={R}")
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    lay = StackLayout(n, int(R), cols, rows)
    if max(lay.width, lay.height) > max_size:
        raise ValueError(f"{n} lightmaps of {R} x {R} texels need a {lay.width} x {lay.height} "
                         f"image, over the {max_size} limit: bake at a lower lightmap resolution")
    return lay


def build_stack(maps: Sequence[np.ndarray], lay: StackLayout) -> np.ndarray:
    """The stack image (H, W, 4) float32, rows bottom-up like ``Image.pixels``.

    ``maps[i]``: tile ``i``, an (R, R, >=3) array with rows bottom-up.
    """
    R = lay.R
    out = np.zeros((lay.height, lay.width, 4), dtype=np.float32)
    out[..., 3] = 1.0
    for i, m in enumerate(maps):
        m = np.asarray(m, dtype=np.float32)[..., :3]
        if m.shape[:2] != (R, R):
            raise ValueError(f"lightmap {i} is {m.shape[1]} x {m.shape[0]}, the others {R} x {R}: "
                             "every fixture lightmap must have the same resolution")
        x0, y0 = lay.origin(i)
        padded = np.pad(m, ((1, 1), (1, 1), (0, 0)), mode="edge")
        out[y0 - 1:y0 + R + 1, x0 - 1:x0 + R + 1, :3] = padded
    return out


def superposition_plan(fixture_props: Sequence[str], uv_map: str, layout: StackLayout | None,
                       daylight: bool = True) -> Plan:
    """Plan for the node group that outputs ``E(x, t)`` (see the module docstring).

    ``fixture_props[i]``: the scene property weighting tile ``i`` of the stack image
    :data:`STACK_IMAGE`; ``daylight`` adds the :data:`DAY_IMAGE` term.
    """
    nodes: list[Node] = [Node("uv", "ShaderNodeUVMap", {"uv_map": uv_map})]
    links: list[tuple[str, Any, str, Any]] = []
    terms: list[tuple[str, Any]] = []
    entries: list[tuple[str, str, int | None]] = [(p, STACK_IMAGE, i) for i, p in enumerate(fixture_props)]
    if daylight:
        entries.append((DAYLIGHT_PROP, DAY_IMAGE, None))
    for i, (prop, image, tile) in enumerate(entries):
        tex, att, mul = f"tex{i}", f"w{i}", f"mul{i}"
        nodes.append(Node(tex, "ShaderNodeTexImage", {"image": image, "interpolation": "Linear",
                                                      "extension": "EXTEND"}))
        if tile is None:
            links.append(("uv", "UV", tex, "Vector"))
        else:
            (sx, sy), (ox, oy) = layout.uv_transform(tile)
            uvt = f"uvt{i}"
            nodes.append(Node(uvt, "ShaderNodeVectorMath", {"operation": "MULTIPLY_ADD"},
                              {1: (sx, sy, 0.0), 2: (ox, oy, 0.0)}))
            links.append(("uv", "UV", uvt, 0))
            links.append((uvt, 0, tex, "Vector"))
        # VIEW_LAYER attribute: looked up in the view layer, then the scene, then the world
        nodes.append(Node(att, "ShaderNodeAttribute", {"attribute_type": "VIEW_LAYER",
                                                       "attribute_name": prop}))
        nodes.append(Node(mul, "ShaderNodeMix", {"data_type": "RGBA", "blend_type": "MULTIPLY",
                                                 "clamp_result": False, "clamp_factor": True},
                          {0: 1.0}))
        links.append((tex, "Color", mul, MIX_A))
        # the daylight weight is a scalar property: its Fac output on all channels
        links.append((att, "Fac" if prop == DAYLIGHT_PROP else "Color", mul, MIX_B))
        terms.append((mul, MIX_OUT))
    if not terms:
        nodes.append(Node("black", "ShaderNodeRGB", {}, {}))
        return Plan(nodes, links, ("black", "Color"))
    acc = terms[0]
    for j, term in enumerate(terms[1:]):
        add = f"add{j}"
        nodes.append(Node(add, "ShaderNodeMix", {"data_type": "RGBA", "blend_type": "ADD",
                                                 "clamp_result": False, "clamp_factor": True},
                          {0: 1.0}))
        links.append((acc[0], acc[1], add, MIX_A))
        links.append((term[0], term[1], add, MIX_B))
        acc = (add, MIX_OUT)
    return Plan(nodes, links, acc)


def texel_centres(R: int) -> np.ndarray:
    """(R, R, 3) UV coordinates of the texel centres of an R x R image, rows bottom-up."""
    c = (np.arange(R) + 0.5) / R
    U, V = np.meshgrid(c, c)
    return np.stack([U, V, np.zeros_like(U)], axis=-1)


def _sample_nearest(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x = np.clip(np.floor(uv[..., 0] * w).astype(int), 0, w - 1)
    y = np.clip(np.floor(uv[..., 1] * h).astype(int), 0, h - 1)
    return img[y, x, :3]


def evaluate(plan: Plan, images: Mapping[str, np.ndarray], attributes: Mapping[str, Any],
             uv: np.ndarray) -> np.ndarray:
    """Evaluate ``plan`` with NumPy at the UV points ``uv`` (..., 3).

    ``images`` by name, (H, W, >=3) with rows bottom-up, point-sampled (the nearest
    texel); ``attributes`` by name (RGB triple or scalar). Only the node types the plan
    uses are supported; this is the reference the Cycles render is checked against.
    """
    by_name = {n.name: n for n in plan.nodes}
    incoming: dict[tuple[str, Any], tuple[str, Any]] = {(t, ts): (f, fs) for f, fs, t, ts in plan.links}
    cache: dict[tuple[str, Any], Any] = {}

    def out(name: str, sock: Any):
        key = (name, sock)
        if key in cache:
            return cache[key]
        n = by_name[name]
        if n.type == "ShaderNodeUVMap":
            v = np.asarray(uv, dtype=float)
        elif n.type == "ShaderNodeVectorMath":
            assert n.settings["operation"] == "MULTIPLY_ADD"
            v = inp(name, 0) * inp(name, 1) + inp(name, 2)
        elif n.type == "ShaderNodeTexImage":
            v = _sample_nearest(np.asarray(images[n.settings["image"]], dtype=float), inp(name, "Vector"))
        elif n.type == "ShaderNodeAttribute":
            a = np.asarray(attributes.get(n.settings["attribute_name"], 0.0), dtype=float)
            if sock == "Fac":
                v = float(a.mean()) if a.ndim else float(a)   # Fac = average of the colour
            else:
                v = np.broadcast_to(a, (3,)).astype(float)
        elif n.type == "ShaderNodeMix":
            fac = float(n.inputs.get(0, 0.5))
            A, B = inp(name, MIX_A), inp(name, MIX_B)
            if n.settings["blend_type"] == "MULTIPLY":
                v = A * (1 - fac) + A * B * fac
            elif n.settings["blend_type"] == "ADD":
                v = A + fac * B
            else:
                raise NotImplementedError(n.settings["blend_type"])
        elif n.type == "ShaderNodeRGB":
            v = np.zeros(3)
        else:
            raise NotImplementedError(n.type)
        cache[key] = v
        return v

    def inp(name: str, sock: Any):
        src = incoming.get((name, sock))
        if src is None:
            return np.asarray(by_name[name].inputs.get(sock, 0.0), dtype=float)
        return np.asarray(out(*src), dtype=float)

    return np.asarray(out(*plan.output), dtype=float)


def superposition_reference(lightmaps: Sequence[np.ndarray], commands: np.ndarray,
                            day: np.ndarray | None = None, w_day: float = 0.0) -> np.ndarray:
    """Direct ``sum_n u_n (.) L_n + w_day L_day`` (the formula, independent of any plan)."""
    commands = np.asarray(commands, dtype=float).reshape(-1, 3)
    acc = np.zeros_like(np.asarray(lightmaps[0], dtype=float)[..., :3])
    for L, u in zip(lightmaps, commands):
        acc = acc + np.asarray(L, dtype=float)[..., :3] * u
    if day is not None:
        acc = acc + w_day * np.asarray(day, dtype=float)[..., :3]
    return acc
