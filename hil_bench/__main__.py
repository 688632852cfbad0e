from hil_bench.cli import main

main()
