"""Files in and out: Gaussian scenes, cameras, language features, scene folders, atomic writes."""
