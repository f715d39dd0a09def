"""The controller process and its control laws."""
