"""execmodel.formats: every byte that touches disk.

The public entry points (import them from their modules; this package imports none of them, so
that a command pays only for the formats it touches):

- reading: ``logs.read_logs``, ``logs.read_diagnoses_file``, ``model_file.read_model``,
  ``profile.read_profile``, ``preconditions_file.read_preconditions_toml``, ``info.describe``;
- writing: ``results`` (diagnoses, corrections, predictions, sweeps, the nightly folder),
  ``outputs.write_rows`` and ``outputs.write_experiences``, ``model_file.write_model``,
  ``summaries`` (the ``--json`` summaries), ``nightly_report.nightly_markdown``;
- checking: ``files.check_output``, ``outputs.check_target``, ``log_formats.sniff_format``;
- errors: ``errors.InputError``.
"""

__all__ = [
    "errors",
    "files",
    "info",
    "log_formats",
    "logs",
    "model_file",
    "nightly_report",
    "outputs",
    "preconditions_file",
    "profile",
    "results",
    "summaries",
]
