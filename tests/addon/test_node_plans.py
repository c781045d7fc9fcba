"""The superposition node plan computes sum_n u_n (.) L_n + w_day L_day (no bpy)."""

import numpy as np
import pytest

from lightloop.addon import logic, node_plans as plans


def _case(rng, n, R):
    L = [rng.uniform(0, 2, (R, R, 3)) for _ in range(n)]   # rows bottom-up
    u = rng.uniform(0, 1, (n, 3))
    return L, u


@pytest.mark.parametrize("n", [1, 2, 7, 60])
@pytest.mark.parametrize("with_day", [False, True])
def test_plan_evaluates_to_the_weighted_sum(n, with_day):
    R = 6
    rng = np.random.default_rng(n + 100 * with_day)
    L, u = _case(rng, n, R)
    ids = [f"F{i}" for i in range(n)]
    names = logic.scene_prop_names(ids)
    lay = plans.stack_layout(n, R)
    plan = plans.superposition_plan([names[f] for f in ids], "lightloop_atlas", lay, daylight=with_day)
    day = rng.uniform(0, 3, (R, R, 3))
    images = {plans.STACK_IMAGE: plans.build_stack(L, lay), plans.DAY_IMAGE: day}
    attrs = {names[f]: u[i] for i, f in enumerate(ids)}
    if with_day:
        attrs[logic.DAYLIGHT_PROP] = 1.0
    got = plans.evaluate(plan, images, attrs, plans.texel_centres(R))
    # the formula, written out independently of the plan and of the stack
    want = np.einsum("nhwk,nk->hwk", np.stack(L), u) + (day if with_day else 0.0)
    assert np.allclose(got, want, rtol=1e-6, atol=1e-6)   # the stack image is float32
    if with_day:   # daylight weight 0 (night, or daylight off) removes exactly the day term
        attrs[logic.DAYLIGHT_PROP] = 0.0
        got0 = plans.evaluate(plan, images, attrs, plans.texel_centres(R))
        assert np.allclose(got0, want - day, rtol=1e-6, atol=1e-6)


def test_plan_is_linear_in_the_commands():
    rng = np.random.default_rng(5)
    L, u = _case(rng, 3, 4)
    names = logic.scene_prop_names(["a", "b", "c"])
    lay = plans.stack_layout(3, 4)
    plan = plans.superposition_plan([names[f] for f in "abc"], "uv", lay, daylight=False)
    imgs = {plans.STACK_IMAGE: plans.build_stack(L, lay)}
    e = lambda uu: plans.evaluate(plan, imgs, {names[f]: uu[i] for i, f in enumerate("abc")},
                                  plans.texel_centres(4))
    v = rng.uniform(0, 1, (3, 3))
    assert np.allclose(e(u + 2 * v), e(u) + 2 * e(v))


def test_stack_tiles_do_not_overlap_and_pad_with_their_own_edge():
    R, n = 5, 7
    L = [np.full((R, R, 3), float(i + 1)) for i in range(n)]
    lay = plans.stack_layout(n, R)
    st = plans.build_stack(L, lay)
    assert st.shape == (lay.height, lay.width, 4)
    for i in range(n):
        x0, y0 = lay.origin(i)
        tile = st[y0 - 1:y0 + R + 1, x0 - 1:x0 + R + 1, :3]   # interior plus its border
        assert np.all(tile == i + 1)                          # nothing from a neighbour
    # uv corners of tile i land just inside its interior
    for i in range(n):
        (sx, sy), (ox, oy) = lay.uv_transform(i)
        x0, y0 = lay.origin(i)
        assert ox * lay.width == pytest.approx(x0) and (ox + sx) * lay.width == pytest.approx(x0 + R)
        assert oy * lay.height == pytest.approx(y0) and (oy + sy) * lay.height == pytest.approx(y0 + R)


def test_stack_layout_limits():
    lay = plans.stack_layout(60, 1024)
    assert (lay.cols, lay.rows) == (8, 8) and lay.width == 8 * 1026 <= plans.MAX_TEXTURE
    with pytest.raises(ValueError, match="lower lightmap resolution"):
        plans.stack_layout(60, 2048)
    with pytest.raises(ValueError, match="same resolution"):
        plans.build_stack([np.zeros((4, 4, 3)), np.zeros((5, 5, 3))], plans.stack_layout(2, 4))


def test_reference_matches_the_formula():
    rng = np.random.default_rng(3)
    L, u = _case(rng, 4, 3)
    ref = plans.superposition_reference(L, u.reshape(-1))
    assert np.allclose(ref, np.einsum("nhwk,nk->hwk", np.stack(L), u))


def test_one_stack_image_whatever_the_number_of_fixtures():
    """EEVEE's sampler limit: the plan binds two images in all (stack + daylight)."""
    lay = plans.stack_layout(60, 8)
    plan = plans.superposition_plan([f"p{i}" for i in range(60)], "lightloop_atlas", lay)
    imgs = {n.settings["image"] for n in plan.nodes if n.type == "ShaderNodeTexImage"}
    assert imgs == {plans.STACK_IMAGE, plans.DAY_IMAGE}
    for n in plan.nodes:
        if n.type == "ShaderNodeMix":
            assert n.settings["clamp_result"] is False   # lightmap sums exceed 1
    assert plan.node("uv").settings["uv_map"] == "lightloop_atlas"
