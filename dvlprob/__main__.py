from dvlprob.app import main

main()
