"""Training tooling of the built-in demo encoder: data generation, training, evaluation, model card.

``python -m tools.demo_encoder.train`` (from a source checkout) rebuilds the shipped weights in
``text2mesh/encoders/demo``; the runtime package only loads them.
"""
