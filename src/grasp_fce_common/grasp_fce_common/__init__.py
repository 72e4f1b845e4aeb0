"""What the grasp-fce packages share, so that each rule and each default is written once."""
