"""Tasks: what a problem is (data, encodings, metrics, verifiers), with no nn and no Machine."""
