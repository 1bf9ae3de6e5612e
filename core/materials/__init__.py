"""Materials: analytic models, Neural-BRDF decoding, corpora."""
