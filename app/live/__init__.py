"""The live system: a camera's frames tracked as they arrive and streamed to a follower (issue #18)."""
