"""The closed loop on a simulated robot with an eye-in-hand RGB-D camera (MODEL.md sections 5-6)."""

from vscli.simulation.config import SimulationConfig
from vscli.simulation.loop import SimulationResult, simulate_loop
from vscli.simulation.run import run_simulation
from vscli.simulation.scenario import Scenario, build_scenario
from vscli.simulation.summary import summarise

__all__ = [
    "Scenario",
    "SimulationConfig",
    "SimulationResult",
    "build_scenario",
    "run_simulation",
    "simulate_loop",
    "summarise",
]
