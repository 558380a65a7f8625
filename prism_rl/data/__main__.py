"""``python -m prism_rl.data``: build the interaction dataset (same as ``prism-build-interactions``)."""

from prism_rl.data.interactions import main

if __name__ == "__main__":
    main()
