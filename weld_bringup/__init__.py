"""Bringup of the welding cell: the sequencer, the ``weld`` CLI, bags, job record and report."""
