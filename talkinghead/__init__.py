"""talkinghead command line: the one place that composes runtime, render and conformation."""
