print("drive: walker placeholder");
