"""What a run leaves and what it is worth: the typed run record and its one writer and reader
(`summary`), built from the plan and what happened (`assemble`), scored and warned about
(`trust`), printed (`report`), drawn (`plot`) and exported as one table (`logs`)."""
