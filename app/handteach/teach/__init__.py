"""Teaching: the live loop, the teach state machine (R/P/L), demonstrations, their MCAP store
and playback."""
