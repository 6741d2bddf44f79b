"""Learning NPField: footprint-varied datasets in checksummed shards, D4 augmentation,
training, and evaluation on unseen maps and arm configurations."""
