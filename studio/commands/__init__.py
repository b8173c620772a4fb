"""The `omniguide` subcommands without a folder of their own: report, train, wrist-path."""
