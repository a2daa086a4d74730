"""The FMU side: the slave base class, the state format, building and the C binary."""
