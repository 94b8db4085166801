"""Gymnasium environments built on the simulation (``uptor_sim/HumanNav-v0``)."""
