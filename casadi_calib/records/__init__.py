"""Typed records of a solve (:class:`Solved`): estimates, exports, samples, noise, sampling,
time offsets, frames and validation, each with its result.json data (``to_json``). Above the
readers of recordings and problem files (``io/``) and below the writers (``outputs/``), which
read these records' attributes, never string keys."""
