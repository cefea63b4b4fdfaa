"""The ensemble side: plan similarity measures, Algorithm 1 selection, and its Zenoh process."""
