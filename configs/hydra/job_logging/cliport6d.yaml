# Python logging of every entry point (each top-level config selects it with
# `override hydra/job_logging: cliport6d`): Hydra's default (console and <output dir>/<script>.log)
# with the root level from the config's `log_level`. WARNING by default, so the INFO chatter of
# libraries (open_clip's ~10 lines per model built) stays off and a stage prints only its progress
# bar and summary line; log_level=INFO (or DEBUG) brings it back.
defaults:
  - default
  - _self_

root:
  level: ${log_level}
