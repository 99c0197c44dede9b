"""The desk scene: model structure, layouts, jitter and the switching line."""

import mujoco
import numpy as np
import pytest

from iagf.errors import IAGFError
from iagf.sim.scene import DEFAULT_LAYOUT, LAYOUTS, Item, Layout, build_model, get_layout


def test_model_has_the_contract_names_and_compiles_without_warnings():
    m = build_model()
    names = {m.body(i).name for i in range(m.nbody)}
    for n in [f"panda_link{i}" for i in range(8)] + ["panda_hand", "panda_leftfinger", "panda_rightfinger"]:
        assert n in names
    for n in "ABC":
        assert f"item_{n}" in names
    assert m.site("tcp").id >= 0
    assert m.opt.timestep == 0.001
    assert m.nu == 9 and list(m.actuator_ctrlrange[:7, 1]) == [87, 87, 87, 87, 12, 12, 12]
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, 200)
    assert sum(d.warning[i].number for i in range(len(d.warning))) == 0


def test_items_have_realistic_size_and_mass():
    for it in DEFAULT_LAYOUT.items:
        assert 0.01 <= it.mass <= 0.05  # 10–50 g
        assert 0.015 <= it.grip_width <= 0.06  # fits the 8 cm gripper
        assert 0.02 <= it.height <= 0.15


def test_jitter_is_seeded_bounded_and_varies():
    a, b, c = DEFAULT_LAYOUT.jittered(5), DEFAULT_LAYOUT.jittered(5), DEFAULT_LAYOUT.jittered(6)
    assert a == b and a != c
    for it, it0 in zip(a.items, DEFAULT_LAYOUT.items):
        assert np.all(np.abs(np.subtract(it.xy, it0.xy)) <= DEFAULT_LAYOUT.jitter)
    assert a.items[0].xy != DEFAULT_LAYOUT.items[0].xy


@pytest.mark.parametrize("goal", ["A", "B", "C"])
def test_switching_line_lies_between_start_and_each_goal_and_detects_crossing(goal):
    lay = DEFAULT_LAYOUT
    line = lay.switch_line(goal)
    s = np.asarray(lay.start_xy)
    g = np.asarray(lay.item(goal).xy)
    assert line.signed_distance(s) < 0 < line.signed_distance(g)
    assert line.signed_distance(s + lay.switch_fraction * (g - s)) == pytest.approx(0.0, abs=1e-12)
    p = np.asarray(line.point)
    n = np.asarray(line.normal)
    assert line.crossed(p - 0.01 * n, p + 0.01 * n)
    assert not line.crossed(p + 0.01 * n, p + 0.02 * n)
    assert not line.crossed(p + 0.01 * n, p - 0.01 * n)
    # from another origin (S3's second prompt)
    o = g + [0.0, 0.05]
    assert lay.switch_line("B" if goal != "B" else "A", origin=o).signed_distance(o) < 0


def test_bad_layouts_are_refused():
    with pytest.raises(IAGFError, match="valid"):
        get_layout("nope")
    with pytest.raises(IAGFError, match="items"):
        Layout(name="x", items=DEFAULT_LAYOUT.items[:2], start_xy=(0.5, 0), plane_z=0.2)
    with pytest.raises(IAGFError, match="shape"):
        Item("A", "glue", "sphere", (0.01,), 0.02, (0.5, 0), (1, 1, 1, 1))
    assert set(LAYOUTS) >= {"default", "mirrored"}


def test_resting_items_sleep_and_the_arm_stays_awake():
    """MuJoCo's sleeping (mjENBL_SLEEP) skips the resting items' contacts (~3× cheaper step);
    the arm, which the controller drives every tick, never sleeps."""
    from iagf.sim.arm import SimArm

    arm = SimArm(seed=None)
    m, d = arm.model, arm.data
    assert m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP
    arm.hold(1500)
    for it in arm.layout.items:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"item_{it.name}")
        assert d.body_awake[b] == 0, f"item {it.name} is awake at rest"
    hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "panda_hand")
    assert d.body_awake[hand] == 1


@pytest.mark.parametrize(("name", "seed"), [("default", None), ("default", 5), ("mirrored", 9)])
def test_the_cached_model_equals_a_fresh_compile_field_by_field(name, seed):
    """build_model copies a cached compile and places the items: it must be the same model."""
    from iagf.sim.scene import compile_model

    lay = LAYOUTS[name] if seed is None else LAYOUTS[name].jittered(seed)
    a, b = build_model(lay), compile_model(lay)
    arrays = [f for f in dir(b) if not f.startswith("_") and isinstance(getattr(b, f), np.ndarray)]
    assert len(arrays) > 100
    differ = [f for f in arrays if not np.array_equal(getattr(a, f), getattr(b, f))]
    assert differ == []
    # stat.center / stat.extent frame MuJoCo's own viewer camera (unused: viser draws the scene)
    viewer_only = {"stat.center", "stat.extent"}
    for struct in ("stat", "opt"):
        sa, sb = getattr(a, struct), getattr(b, struct)
        for f in dir(sb):
            if (not f.startswith("_") and f"{struct}.{f}" not in viewer_only
                    and isinstance(getattr(sb, f), (float, int, np.ndarray))):
                assert np.array_equal(getattr(sa, f), getattr(sb, f)), f"{struct}.{f}"
    assert build_model(lay) is not build_model(lay)  # each call gets its own copy
