"""Identification of the sloshing model's wn and xi from recorded free oscillations."""
