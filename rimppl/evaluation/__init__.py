"""Evaluating a trained reasoner: the deterministic unroll per supervision step
(:mod:`~rimppl.evaluation.unroll`), particles (:mod:`~rimppl.evaluation.particles`) with
their decoders (:mod:`~rimppl.evaluation.decoders`) and the comparison at equal network calls
(:mod:`~rimppl.evaluation.compare`), the memory a particle batch needs
(:mod:`~rimppl.evaluation.memory`), and a state-space model with its exact Kalman
filter (:mod:`~rimppl.evaluation.lgssm`)."""
