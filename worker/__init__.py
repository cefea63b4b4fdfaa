"""Worker side of ENS-LSR: one ensemble member's roadmap build and planning."""
