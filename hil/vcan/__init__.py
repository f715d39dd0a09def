"""SocketCAN vcan, natively or in a user-mode Linux guest, and the test runner."""
