"""The highway merge driving domain: highway-env's merge road with N vehicles (see ``scenario``)."""
