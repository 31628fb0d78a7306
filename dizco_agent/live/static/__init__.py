"""The live-play page's files; a package only so that setuptools ships them with the wheel."""
