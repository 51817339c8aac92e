"""Losses: the triplet term with static or dynamic margin, and the pair term."""
