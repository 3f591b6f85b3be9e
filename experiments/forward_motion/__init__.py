"""The forward-motion study: its variants, runner, recipes and notes."""
