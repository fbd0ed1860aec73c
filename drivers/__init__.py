"""The cell's drivers: the protocol (``drivers.protocol``), frames (``drivers.frames``), the simulated
cell (``drivers.sim``) and the hardware drivers."""
