"""The subcommands of `marlguard`: each parses its flags, calls the library, prints."""
