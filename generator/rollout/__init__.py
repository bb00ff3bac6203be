"""Rollouts of a team under an attack: the loop, finished episode batches, clean evaluation, damage, live publishing."""
