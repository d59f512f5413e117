from sb3_tedqn.cli import main

main()
