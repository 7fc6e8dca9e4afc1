"""Input and output: the writer protocol and its USD and null writers, USD attribute carry-over, baking,
the preview window."""
