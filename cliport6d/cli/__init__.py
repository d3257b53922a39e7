"""The entry points: ``scripts/<name>.py`` in a checkout, ``cliport6d-<name>`` once installed
(``[project.scripts]`` in pyproject.toml). Each module's docstring is its usage."""
