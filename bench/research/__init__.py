"""Research-only studies: questions asked once (a ceiling, an early small real-frame run), kept runnable."""
