"""Flying a mission before it flies: JSBSim flight dynamics under an ArduPlane-like autopilot (issue 23).

The modules, bottom up: :mod:`~mavplan.sim.state` and :mod:`~mavplan.sim.track` (what passes between
the parts), :mod:`~mavplan.sim.airframe` (the JSBSim aircraft, its wind and turbulence),
:mod:`~mavplan.sim.attitude`, :mod:`~mavplan.sim.guidance`, :mod:`~mavplan.sim.autopilot` and
:mod:`~mavplan.sim.params` (the simulated ArduPlane), :mod:`~mavplan.sim.plane` (all of it stepped
together), :mod:`~mavplan.sim.judge` (a track by check's rules), :mod:`~mavplan.sim.simulate` (flights
and sweeps) and :mod:`~mavplan.sim.vehicle_link` (the simulated vehicle over MAVLink).
"""

#: turbulence levels (MIL-F-8785C, :mod:`mavplan.sim.turbulence`), as the options name them
TURBULENCE_LEVELS = ("light", "moderate", "severe")
