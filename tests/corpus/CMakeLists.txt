# The bad-input corpus (issue 9): malformed inputs for every reader, generated at test time.
