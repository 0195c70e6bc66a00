"""Ground-truth synthesis: exact shadow masks, depths and RGB renders with Mitsuba."""
