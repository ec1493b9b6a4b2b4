"""Step e, cutting: a level minus its children's cavities cut by a plane into closed pieces."""
