"""The chunk family's data: ALOHA's HDF5 episodes (ACT's layout), scripted recording, data
folders and the chunk policies' training sets."""
