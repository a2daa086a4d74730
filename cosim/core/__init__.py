"""The numpy core, bundled into the FMUs: parameters, model, plant steps, control law,
ground signals."""
