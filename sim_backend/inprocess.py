"""The emulated leg for a run inside the controller's own process with no bus in between (a
sweep's runs, ``hil bench``'s offline figure): what ``hil.sweep`` and ``hil.benchmark`` are given
by their command modules, so that they do not import the emulator (the layer rule).

    leg = InProcess(cfg)                    # lockstep, the truth kept in memory
    run_hop(cfg, interface="sim", lockstep=True, bus_kwargs={"bus_factory": leg.bus_factory}, ...)
    leg.settle(cycles); truth = leg.truth_columns(); leg.close()

The class itself is what is passed (picklable by reference: a sweep's worker processes and Ray
tasks import it by name). ``InProcess.with_values`` and ``InProcess.table`` are the config's
emulator side (``sim_backend.config``), for the sweep's checks of ``emulator.*`` keys;
``InProcess.absolute`` its rule for ``[emulator.randomize]`` keys (``sim_backend.overrides``).
"""

from __future__ import annotations

from collections.abc import Mapping

from sim_backend.config import emulator_config, with_values
from sim_backend.overrides import absolute
from sim_backend.server import Emulator, SimBus
from sim_backend.truth import TruthRecord


class InProcess:
    """One emulated leg (``sim_backend.server.Emulator``, lockstep) on ``SimBus``: frames through
    the wire codec both ways, no thread, no wall clock, no wire model (no bus load to count)."""

    with_values = staticmethod(with_values)       # Config with emulator.* keys too, validated
    table = staticmethod(emulator_config)         # Config -> its [emulator] table, validated
    absolute = staticmethod(absolute)             # a [emulator.randomize] key as a config path

    def __init__(self, cfg, *, truth: bool = True) -> None:
        self.truth = TruthRecord() if truth else None
        self.emulator = Emulator(cfg, lockstep=True, truth_log=self.truth)
        self.emulator.use_bus(wires=False)
        self.bus_factory = SimBus.factory(self.emulator)

    def advance(self) -> None:
        """One control period of physics with no frame (the emulator goes on alone)."""
        self.emulator.advance()

    def settle(self, cycles: int) -> None:
        for _ in range(cycles):
            self.emulator.advance()

    def truth_columns(self) -> Mapping[str, list]:   # drivers.logfile.RowColumns, or {}
        return self.truth.as_columns() if self.truth is not None else {}

    def close(self) -> None:
        self.emulator.close()
