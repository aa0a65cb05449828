"""Pictures and tables for people: trajectory plots, GIFs, summaries."""
