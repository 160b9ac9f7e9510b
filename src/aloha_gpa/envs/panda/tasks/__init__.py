"""The Panda suite's tasks, one file each (a :class:`~aloha_gpa.envs.panda.task.TaskDefinition`)."""
