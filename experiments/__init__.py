"""The composition root: the ``annieway`` command line, evaluation loops, reports."""
