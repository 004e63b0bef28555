"""Floor plans stored in the database (the JSON format itself is the top-level ``floorplans`` package)."""
