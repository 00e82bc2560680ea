"""Where each quantity sits in the state vector and in a block's basis.

State (18): body specific force at the body origin f (0-2) and its rate fdot (3-5), body rate
Omega (6-8) and angular acceleration alpha (9-11), each disc's bias b (12-14) and its drift
rate bdot (15-17). Columns of per-disc arrays are the discs about X, Y, Z; disc d sees body
axes p = (d + 1) % 3 (cos) and q = (d + 2) % 3 (sin) and spins about k = d.

Basis of one disc over one block (tau scaled to [-1, 1) across the block):
cos, sin, tau cos, tau sin, 1, tau, cos 2 theta, sin 2 theta.
"""
F, FD, OM, AL, B, BD = 0, 3, 6, 9, 12, 15
NX = 18
NB = 8
"""Basis functions per disc and block."""
PAIRS = 9
"""(value, derivative) pairs: f, Omega and b per axis or disc; state i pairs with i + 3."""
PAIR_FIRST = (0, 1, 2, 6, 7, 8, 12, 13, 14)

FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
"""numba's fast-math flags for the kernels: every one but "no NaN" and "no infinity", which
would let the compiler drop the kernels' checks for them."""
