"""Dynamics models: building blocks (graph, encoder, latent, decoder, ODE, metrics), the
LightningModule base and the paper's variants. Nothing here imports the simulator."""
