"""Hand-built p-tools of everyday tools, for tests, examples and sanity checks of the tasks.

Each entry of :data:`EXAMPLE_TOOLS` is a ``(25,)`` float64 p-tool vector (layout in
``ptool_jax._ptool``): ``[grasp a1 a2 a3 e1 e2 Kx Ky k t, action (same 9), ga_vec (3),
a_orient ZYZ (3), mass]``, lengths in metres, angles in radians, mass in kg, in the
canonical frame (grasp centre at the origin, grasp axes = frame axes, handle along z).

Conventions that matter for the tasks (TASKS.md, "Orientation for the task"): the task
frame aligns the *action part's local z axis* with the task's action vector, so

- a striking face (hammer head) has its local z along the strike direction,
- a flat blade (spatula, knife) has its local z along the blade's normal (thin axis),
- a superparaboloid bowl opens towards its local +z,
- a single-part tool (``ga_vec = 0``, grasp = action) uses its own z axis (the long
  axis of a chopstick, pencil or rolling pin).

P-tools have uniform density (METHOD.md 4), so the hammer's mass is shared by volume
between handle and head, not steel-heavy at the head: that is the representation's
limit, not a bug of these examples.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EXAMPLE_TOOLS", "example_tool", "part"]

_H = np.pi / 2
#: ZYZ angles turning the action's local z onto the canonical +x axis (``Ry(pi/2)``).
Z_TO_X = (0.0, _H, 0.0)
#: ZYZ angles of ``Rx(-pi/2)``: local z -> canonical +y, local y -> canonical -z.
Z_TO_Y = (_H, _H, -_H)


def part(a1: float, a2: float, a3: float, e1: float = 1.0, e2: float = 1.0, kx: float = 0.0, ky: float = 0.0,
         k: float = 0.0, paraboloid: bool = False) -> np.ndarray:
    """One SQ's 9 numbers ``[a1 a2 a3 e1 e2 Kx Ky k t]`` (m; ``t = -1`` superparaboloid)."""
    return np.array([a1, a2, a3, e1, e2, kx, ky, k, -1.0 if paraboloid else 0.0])


def _tool(grasp: np.ndarray, action: np.ndarray | None, ga_vec=(0.0, 0.0, 0.0), a_orient=(0.0, 0.0, 0.0),
          mass: float = 0.1) -> np.ndarray:
    """A 25-vector; ``action=None`` makes a single-part tool (grasp = action, ga_vec 0)."""
    if action is None:
        action, ga_vec, a_orient = grasp, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return np.concatenate([grasp, action, np.asarray(ga_vec, float), np.asarray(a_orient, float), [mass]])


#: Claw-less hammer: 28 cm oval wooden handle (e1 0.3: flat ends), box-like steel head
#: 3.2 x 3.2 x 11 cm across the handle top, its striking axis (local z) along canonical
#: +x. 0.5 kg.
HAMMER = _tool(part(0.014, 0.011, 0.14, 0.3, 0.9), part(0.016, 0.016, 0.055, 0.2, 0.2),
               ga_vec=(0.0, 0.0, 0.156), a_orient=Z_TO_X, mass=0.5)

#: Chopstick: one 24 cm round stick, 7 mm thick at the grip end tapering to ~4 mm
#: (Kx = Ky = -0.4 towards +z). 5 g, single part.
CHOPSTICK = _tool(part(0.0035, 0.0035, 0.12, 0.3, 1.0, -0.4, -0.4), None, mass=0.005)

#: Light plastic spatula: flat 18 cm handle (2 x 1 cm), thin 7 x 9 x 0.3 cm blade
#: continuing the handle (blade normal = local z = canonical y). 30 g.
PLASTIC_SPATULA = _tool(part(0.010, 0.005, 0.09, 0.3, 0.5), part(0.035, 0.045, 0.0015, 0.2, 0.3),
                        ga_vec=(0.0, 0.0, 0.135), a_orient=Z_TO_Y, mass=0.03)

#: Metal turner: 20 cm handle (2.4 x 1.6 cm), flat steel blade 8 x 10 x 0.2 cm
#: (a1 0.04 width, a2 0.05 length along the handle, a3 0.001 half-thickness). 0.12 kg.
SPATULA = _tool(part(0.012, 0.008, 0.10, 0.3, 0.5), part(0.04, 0.05, 0.001, 0.2, 0.3),
                ga_vec=(0.0, 0.0, 0.155), a_orient=Z_TO_Y, mass=0.12)

#: Pencil: one 17.5 cm round stick, 7 mm thick. 6 g, single part.
PENCIL = _tool(part(0.0035, 0.0035, 0.0875, 0.25, 1.0), None, mass=0.006)

#: Rolling pin: one 40 cm wooden cylinder, 5 cm diameter (e1 0.15: flat ends). 0.5 kg.
ROLLING_PIN = _tool(part(0.025, 0.025, 0.20, 0.15, 1.0), None, mass=0.5)

#: Bottle held by the neck: neck 2.4 cm wide, 8 cm long (the grasp), body 7 cm wide,
#: 20 cm tall below it (the action, same axis). 0.5 kg.
BOTTLE = _tool(part(0.012, 0.012, 0.04, 0.3, 1.0), part(0.035, 0.035, 0.10, 0.3, 1.0),
               ga_vec=(0.0, 0.0, -0.14), mass=0.5)

#: Fork: flat 18 cm handle (1.6 x 0.6 cm), flat head of tines 2.4 x 6 x 0.3 cm
#: continuing the handle (same axes). 40 g.
FORK = _tool(part(0.008, 0.003, 0.09, 0.3, 0.5), part(0.012, 0.0015, 0.03, 0.3, 0.3),
             ga_vec=(0.0, 0.0, 0.12), mass=0.04)

#: Kitchen knife: 11 cm handle (2 x 1.4 cm), thin blade 12 cm long, 2.4 cm high,
#: 1.6 mm thick continuing the handle (blade normal = local z = canonical y). 80 g.
KNIFE = _tool(part(0.010, 0.007, 0.055, 0.3, 0.5), part(0.012, 0.06, 0.0008, 0.2, 0.3),
              ga_vec=(0.0, 0.0, 0.115), a_orient=Z_TO_Y, mass=0.08)

#: Bowl: one solid superparaboloid 14 cm across, 5 cm deep, opening towards +z
#: (apex at the origin). 0.2 kg, single part.
BOWL = _tool(part(0.07, 0.07, 0.05, 1.0, 1.0, paraboloid=True), None, mass=0.2)

#: Ladle: flat 24 cm handle (1.6 x 0.8 cm) and a paraboloid bowl 8 cm across, 3.5 cm
#: deep beside the handle's top end, opening towards canonical +x (local z -> +x). 0.1 kg.
LADLE = _tool(part(0.008, 0.004, 0.12, 0.3, 0.5), part(0.04, 0.04, 0.035, 1.0, 1.0, paraboloid=True),
              ga_vec=(-0.02, 0.0, 0.16), a_orient=Z_TO_X, mass=0.1)

#: Name -> ``(25,)`` p-tool vector (m, rad, kg).
EXAMPLE_TOOLS: dict[str, np.ndarray] = {
    "hammer": HAMMER,
    "chopstick": CHOPSTICK,
    "plastic_spatula": PLASTIC_SPATULA,
    "spatula": SPATULA,
    "pencil": PENCIL,
    "rolling_pin": ROLLING_PIN,
    "bottle": BOTTLE,
    "fork": FORK,
    "knife": KNIFE,
    "bowl": BOWL,
    "ladle": LADLE,
}


def example_tool(name: str) -> np.ndarray:
    """A copy of :data:`EXAMPLE_TOOLS` ``[name]``; ``ValueError`` listing the names otherwise."""
    if name not in EXAMPLE_TOOLS:
        raise ValueError(f"unknown example tool {name!r}; known: {', '.join(EXAMPLE_TOOLS)}")
    return EXAMPLE_TOOLS[name].copy()
