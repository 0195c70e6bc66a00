"""Scenes: Mitsuba 3 XML files plus a TOML sidecar with shadowcarve's additions."""
