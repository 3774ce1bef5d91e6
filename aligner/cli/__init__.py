"""The `aligner` command line: the parser and entry point, one module per subcommand, the run configuration file, progress and failure messages."""
