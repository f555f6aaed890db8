"""`oc-mappo`: one console script, one module per subcommand."""
