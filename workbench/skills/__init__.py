"""The skill library: skills, their specs, outcome collection and the loaded library."""
