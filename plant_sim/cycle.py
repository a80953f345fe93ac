"""The one plant cycle: sensors, then frames, then the wheel ECU step, then forces, then advance.

Control cycle ``k`` starts at instant ``t_k = k T`` (tick ``k * steps_per_cycle``):

1. **sensors**: the loop's state at ``t_k`` (:meth:`PlantLoop.sample`);
2. **frames**: the ECU side sends what the simulated sensor ECUs measured
   (:meth:`EcuSide.send_sensors`); a wheel ECU sees its own sensor frame there;
3. **wheel ECU step**: the ECU side hands the wheel ECUs the commands that answer cycle
   ``k`` and gates them (stale or invalid: zero force) (:meth:`EcuSide.actuate`);
4. **forces**: the gated forces act from ``t_k + D_apply`` (``apply_delay_ticks``; until
   then the previous forces act);
5. **advance**: the loop integrates up to ``t_{k+1}``.

The ECU side is the harness's (:mod:`hil.sim.offline`: every ECU in-process through the
codec; :mod:`hil.nodes.plant`: the bus, lockstep); this module imports nothing of the
ECUs. ``D_apply`` is the one place where the instant forces take effect is chosen, the
same for every runner that drives the cycle. The plant node in real time runs steps 1
and 2 at wall-clock instants and applies each command at its arrival tick instead.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from plant_sim.loop import PlantLoop, PlantResult, Sample

Forces = tuple[float, float, float, float]  # N, wheel order fourwics_contract.WHEELS


class EcuSide(Protocol):
    """The ECUs around the car, as one plant cycle sees them (wired by the harness)."""

    def send_sensors(self, k: int, sample: Sample) -> None:
        """Step 2: the sensor ECUs send cycle ``k``'s frames of ``sample``."""
        ...

    def actuate(self, k: int) -> Forces | None:
        """Step 3: the wheel ECUs take the commands answering cycle ``k`` and gate them;
        the forces they apply (N), or None when the run is stopped."""
        ...


class PlantCycle:
    """Drives ``loop`` through control cycles with ``ecus``; the wheel ECUs' forces act
    ``apply_delay_ticks`` plant steps after each control instant (0: at the instant)."""

    def __init__(self, loop: PlantLoop, ecus: EcuSide, apply_delay_ticks: int = 0) -> None:
        if not 0 <= apply_delay_ticks <= loop.steps_per_cycle:
            raise ValueError(f"forces must act within the control period: delay "
                             f"{apply_delay_ticks} ticks, period {loop.steps_per_cycle}")
        self.loop = loop
        self.ecus = ecus
        self.apply_delay_ticks = apply_delay_ticks

    @property
    def n_cycles(self) -> int:
        return self.loop.n_cycles

    def tick_of(self, k: int) -> int:
        """The plant tick of control instant ``k``."""
        return k * self.loop.steps_per_cycle

    def run_cycle(self, k: int) -> bool:
        """Control cycle ``k`` (the loop is at its instant); False when the ECU side stopped."""
        self.ecus.send_sensors(k, self.loop.sample(k))
        forces = self.ecus.actuate(k)
        if forces is None:
            return False
        self.loop.apply(forces, self.tick_of(k) + self.apply_delay_ticks)
        self.loop.advance_to(self.tick_of(k + 1))
        return True

    def run(self, progress: Callable[[int], None] | None = None) -> PlantResult:
        """Every cycle (``progress(k)`` after each), or up to a stop; the plant's result."""
        for k in range(self.n_cycles):
            if not self.run_cycle(k):
                break
            if progress is not None:
                progress(k)
        return self.loop.result()
