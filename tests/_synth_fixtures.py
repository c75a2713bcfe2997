"""Shared small settings for the data_synth / dataset tests (small face counts keep them fast)."""

SMALL_FACES = {"hand": 900, "body": 2000, "face": 2000}
