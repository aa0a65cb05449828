"""Dynamics models: building blocks (graph, encoder, latent, decoder, ODE, metrics), the
LightningModule bases (``spec_module`` shared with the planner, ``base``), the paper's variants
and the torch-free ``catalog`` of their names. Nothing here imports the simulator."""
