"""Commissioning procedures the cycle runs while they are active (DESIGN §8): each one
small object with start / step per tick / outcome, behind :class:`base.Procedure`."""
