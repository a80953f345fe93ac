"""The node table: every process of a run, its DBC nodes, ECU application and priority.

The one list of nodes; the CLI choices, the process set of a controller configuration,
receive filters (from each DBC node's receive list) and bus-load configurations are
derived from it. ``controllers``: the controller configurations the node runs in;
``priority_offset``: SCHED_FIFO priority relative to the run's base (None: never FIFO);
``ecu``: the ECU application class (None: the plant hosts wheel ECUs and the simulated
body sensors; the logger only listens); ``wheel``: the corner of a local ECU.
"""

from __future__ import annotations

from firmware_py.calibration import Calibration
from firmware_py.ecu.center import CenterEcu
from firmware_py.ecu.centralized import CentralizedEcu
from firmware_py.ecu.centralized_preview import CentralizedPreviewEcu
from firmware_py.ecu.local import LocalEcu
from firmware_py.signals import WHEELS

# ``centralized-preview``: the centralized LQG with the preview 4WICS's center gets (the
# fair baseline)
CONTROLLERS = ("4wics", "locals-only", "centralized", "centralized-preview", "passive")
# the two-layer configurations: ``locals-only`` is 4WICS with the center's targets at zero
# (the ablation that shows what the center layer contributes)
HIERARCHICAL = ("4wics", "locals-only")


def calibration_kind(controller: str) -> str | None:
    """The calibration kind configuration ``controller`` loads (None: passive needs none)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose from "
                         f"{', '.join(CONTROLLERS)}")
    if controller == "passive":
        return None
    if controller == "centralized-preview":
        return controller
    return "4wics" if controller in HIERARCHICAL else "centralized"


class NodeSpec:
    """One row of the node table (read-only by convention)."""

    __slots__ = ("controllers", "dbc_nodes", "ecu", "name", "priority_offset", "wheel")

    def __init__(self, name: str, dbc_nodes: tuple[str, ...], ecu: type | None,
                 controllers: tuple[str, ...], priority_offset: int | None,
                 wheel: str | None = None) -> None:
        self.name = name
        self.dbc_nodes = dbc_nodes
        self.ecu = ecu
        self.controllers = controllers
        self.priority_offset = priority_offset
        self.wheel = wheel

    def __repr__(self) -> str:
        return f"NodeSpec({self.name!r}, {self.dbc_nodes!r})"


NODES: tuple[NodeSpec, ...] = (
    # the simulated hardware preempts the controllers it serves
    NodeSpec("plant", (*(f"WHEEL_{w}" for w in WHEELS), "BODY"), None, CONTROLLERS, 2),
    # its targets are what the four locals wait for
    NodeSpec("center", ("CENTER",), CenterEcu, HIERARCHICAL, 1),
    *(NodeSpec(f"local_{w.lower()}", (f"LOCAL_{w}",), LocalEcu, HIERARCHICAL, 0, w)
      for w in WHEELS),
    NodeSpec("centralized", ("CENTRAL",), CentralizedEcu, ("centralized",), 0),
    NodeSpec("centralized_preview", ("CENTRAL",), CentralizedPreviewEcu,
             ("centralized-preview",), 0),
    # below the controllers (on no event chain; kernel receive stamps keep its log times
    # exact when it lags) but above normal tasks, so its socket never overflows
    NodeSpec("logger", ("LOGGER",), None, CONTROLLERS, -1),
)
NODE_BY_NAME = {n.name: n for n in NODES}
NODE_NAMES = tuple(n.name for n in NODES)


def node(name: str) -> NodeSpec:
    """The table row of ``name``; ValueError naming the choices."""
    spec = NODE_BY_NAME.get(name)
    if spec is None:
        raise ValueError(f"unknown node {name!r}; nodes: {', '.join(NODE_NAMES)}")
    return spec


def build_ecu(spec: NodeSpec, cal: Calibration, speed_m_s: float, controller: str = "4wics"
              ) -> CenterEcu | LocalEcu | CentralizedEcu:
    """The ECU application of row ``spec`` with calibration ``cal`` (its period and
    D_apply give the give-up instants); ``speed_m_s`` for the center's rear preview
    delay; ``controller`` the configuration (``locals-only``: the center sends zero
    targets)."""
    if spec.ecu is LocalEcu and spec.wheel is not None:
        return LocalEcu(spec.wheel, cal)
    if spec.ecu is CenterEcu:
        return CenterEcu(cal, speed_m_s, targets=controller != "locals-only")
    if spec.ecu is CentralizedEcu:
        return CentralizedEcu(cal)
    if spec.ecu is CentralizedPreviewEcu:
        return CentralizedPreviewEcu(cal, speed_m_s)
    raise ValueError(f"node {spec.name!r} runs no controller ECU")


def controller_nodes(controller: str) -> tuple[str, ...]:
    """The controller processes of a configuration (its ECU nodes, besides the plant)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose from "
                         f"{', '.join(CONTROLLERS)}")
    return tuple(n.name for n in NODES if n.ecu is not None and controller in n.controllers)


def transmitting_dbc_nodes(controller: str | None) -> frozenset[str]:
    """DBC nodes that send in ``controller``'s configuration (None: every node)."""
    if controller is not None and controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose from "
                         f"{', '.join(CONTROLLERS)}")
    return frozenset(d for n in NODES if n.name != "logger"
                     and (controller is None or controller in n.controllers)
                     for d in n.dbc_nodes)
