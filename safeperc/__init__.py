"""safeperc: safety-aware perception — a PyBullet world, a Pix2Seq-style detector, and RL fine-tuning
with rewards compiled from rulebook rule files. Uses only rulebook's public API."""
