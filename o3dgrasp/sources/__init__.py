"""Where part geometry comes from: each source turns a file into a triangle mesh."""
