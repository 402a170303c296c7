this: is: not: FileStorage
  [[[
