"""Peer solvers for the QCQP benchmark."""
