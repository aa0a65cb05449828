# metrics.csv in the run directory (what `hdril fit` writes when no logger is configured).
# Combine logger files: -c conf/logger/csv.yaml -c conf/logger/tensorboard.yaml
trainer:
  logger+:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args:
        save_dir: .             # ".": the run directory (hdril fills it in)
