"""The recipes' hydra configs: a package, so that hydra finds them (pkg://chapter_trl.conf) in
an installed wheel as in the repository."""
