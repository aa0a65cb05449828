# Weights & Biases, offline into <run>/wandb unless WANDB_MODE says otherwise
# (upload later with `wandb sync`). Needs the extra: pip install 'hdril[wandb]'
trainer:
  logger+:
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args:
        project: hdril
        log_model: false        # true / "all": checkpoints as wandb artifacts
      dict_kwargs:
        entity: null            # your wandb team or user name
