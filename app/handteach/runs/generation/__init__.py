"""Many demonstrations from a few: generation in simulation (MimicGen's way).

``plan`` checks the sources and draws each attempt's scene; ``episode`` runs one attempt in a
simulator of its own; ``campaign`` hands attempts to workers and keeps the first successes in
attempt order, resumable.
"""
