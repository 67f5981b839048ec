"""Flying a mission before it flies: JSBSim flight dynamics under an ArduPlane-like autopilot (issue 23)."""
