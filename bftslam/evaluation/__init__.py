"""Evaluation of a recorded or in-process run: the run summary (``run``), plots (``plots``,
matplotlib: import it explicitly) and the ``faults`` section (``faults``). APE and the file
exports it writes are ``runfiles.ape`` and ``runfiles.export``."""
