"""Read-only viewers served beside the sessions: live spectating and replays of recorded trials."""
