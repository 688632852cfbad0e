from firmware_emulator.cli import main

main()
