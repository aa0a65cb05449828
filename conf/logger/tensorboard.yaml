# TensorBoard event files in the run directory: tensorboard --logdir runs/
# Needs the extra: pip install 'hdril[tensorboard]'
trainer:
  logger+:
    - class_path: lightning.pytorch.loggers.TensorBoardLogger
      init_args:
        save_dir: .             # ".": the run directory (hdril fills it in)
