"""blimp-flash: the firmware image header (image.py), the host side of ST's AN3155 serial
bootloader protocol (bootloader.py) and the command line (cli.py: main(argv))."""
