"""Farm and CI tools: image compare (idiff-compatible), goldens, contact sheets and key
maps, the pytest fixture."""
