"""The jobs: sweeps, the controller bench and its reports, the demo, figures."""
