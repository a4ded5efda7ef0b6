"""The robot description shared by the simulator, the controller and the web UI (PAL Talos)."""
