"""The world model: DARPA RNDF/MDF readers and the road graph built from them (paper §III)."""
