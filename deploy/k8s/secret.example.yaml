# A template: copy it, put in the real URL, and apply it before anything else. Never commit the copy.
#   kubectl create secret generic shelfscan-db \
#     --from-literal=SHELFSCAN_DATABASE_URL='postgresql+psycopg://shelfscan:PASSWORD@HOST:5432/shelfscan'
# does the same without a file.
apiVersion: v1
kind: Secret
metadata:
  name: shelfscan-db
  labels:
    app.kubernetes.io/name: shelfscan
type: Opaque
stringData:
  SHELFSCAN_DATABASE_URL: "postgresql+psycopg://shelfscan:CHANGE-ME@postgres.example.internal:5432/shelfscan"
