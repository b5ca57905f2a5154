"""The OSM extract each fleet imported: stored in the database, materialised once per process for osmium."""
