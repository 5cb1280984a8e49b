"""Command-line front end of esiac_sym (installed as the package ``esiac_cli``)."""
