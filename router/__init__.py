"""The Zenoh router process (``ail router``): the meeting point of a run across hosts."""
