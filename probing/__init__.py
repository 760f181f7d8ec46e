"""Pure flux-probing computation: arrays in, arrays out. Imports nothing of ours."""
