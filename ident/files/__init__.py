"""Files the user gives and gets: typed reads of YAML values, outputs written atomically, figure formats."""
