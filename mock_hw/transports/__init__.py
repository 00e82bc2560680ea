"""Links the emulated rig serves hosts on: pty, TCP, slcan over pty, python-can virtual."""
