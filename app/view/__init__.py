"""What a tab's viser scene shows: the Panda, desk and items, the field overlay, the researcher panel."""
