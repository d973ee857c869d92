"""What a person looks at: the studies' figures, the HTML flight report, the marker scene."""
