"""The simulated cell on pybullet: the embedded default that needs no hardware.

``make_sim_cell(seed=..., gui=..., **scenario_overrides)`` returns a :class:`drivers.protocol.Cell`.
"""


def make_sim_cell(*args, **kwargs):
    """Build the pybullet cell (imported lazily so that ``drivers.sim.tactile`` loads without pybullet)."""
    from drivers.sim.cell import make_sim_cell as _make

    return _make(*args, **kwargs)
