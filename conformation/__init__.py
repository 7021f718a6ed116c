"""Offline builder: turns speaker data (or the phantom) into conformation packages."""
