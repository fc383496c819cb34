"""The paper's math in numpy, GL-free and exact (float64). Imports nothing else of ours."""
