"""Problem files: TOML tables with their line numbers (:mod:`.tables`), the keys' types, defaults
and ``ProblemSpec`` (:mod:`.declarations`), the parser (:mod:`.spec`) and the ``[verify]`` table
(:mod:`.verify_keys`)."""
