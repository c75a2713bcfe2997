"""data_synth: procedural articulated shape families (hand, body, face) with ground truth."""
