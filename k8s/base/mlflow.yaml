# The MLflow tracking server: PostgreSQL backend store, artifacts in MinIO/S3 (proxied: clients upload through
# the server, so only the server holds S3 credentials). Inside the cluster: http://pico-mlflow:5000; from a laptop:
# kubectl -n pico port-forward svc/pico-mlflow 5000:5000, then http://127.0.0.1:5000.
# It lets in only its users: MLflow's basic-auth app, its admin and CSRF key from the Secret pico-mlflow-auth
# (admin-username, admin-password, flask-secret-key), users and permissions in PostgreSQL beside the runs.
# docker/mlflow-entrypoint.sh writes the auth config and refuses an empty or default admin password. The Ray and
# training pods log in with the Secret pico-mlflow-client (username, password).
apiVersion: v1
kind: Service
metadata:
  name: pico-mlflow
  labels:
    app.kubernetes.io/name: mlflow
spec:
  selector:
    app.kubernetes.io/name: mlflow
  ports:
    - name: http
      port: 5000
      targetPort: http
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: pico-mlflow
  labels:
    app.kubernetes.io/name: mlflow
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: mlflow
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mlflow
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: mlflow
          image: pico-mlflow
          command: ["/usr/local/bin/mlflow-entrypoint.sh"]  # the image's: auth config, then `mlflow server`
          args:
            - --host=0.0.0.0
            - --port=5000
            - --app-name=basic-auth
            - --backend-store-uri=postgresql://$(PGUSER)@pico-postgres:5432/mlflow
            - --artifacts-destination=s3://mlflow
            - --serve-artifacts
          ports:
            - name: http
              containerPort: 5000
          env:
            - name: PGUSER
              valueFrom:
                secretKeyRef:
                  name: pico-postgres
                  key: username
            - name: PGPASSWORD  # read by libpq: the password stays out of the command line
              valueFrom:
                secretKeyRef:
                  name: pico-postgres
                  key: password
            - name: MLFLOW_S3_ENDPOINT_URL
              value: http://pico-minio:9000
            - name: AWS_ACCESS_KEY_ID
              valueFrom:
                secretKeyRef:
                  name: pico-minio
                  key: root-user
            - name: AWS_SECRET_ACCESS_KEY
              valueFrom:
                secretKeyRef:
                  name: pico-minio
                  key: root-password
            - name: MLFLOW_SERVER_ALLOWED_HOSTS  # MLflow >= 3.5 checks the Host header
              value: "pico-mlflow,pico-mlflow:5000,pico-mlflow.pico,pico-mlflow.pico:5000,pico-mlflow.pico.svc,pico-mlflow.pico.svc:5000,pico-mlflow.pico.svc.cluster.local,pico-mlflow.pico.svc.cluster.local:5000,localhost:5000,127.0.0.1:5000"
            - name: MLFLOW_AUTH_ADMIN_USERNAME
              valueFrom:
                secretKeyRef:
                  name: pico-mlflow-auth
                  key: admin-username
            - name: MLFLOW_AUTH_ADMIN_PASSWORD  # the entry point refuses an empty or default one
              valueFrom:
                secretKeyRef:
                  name: pico-mlflow-auth
                  key: admin-password
            - name: MLFLOW_FLASK_SERVER_SECRET_KEY  # CSRF key of the basic-auth app
              valueFrom:
                secretKeyRef:
                  name: pico-mlflow-auth
                  key: flask-secret-key
            - name: MLFLOW_AUTH_DATABASE_URI  # users and permissions, beside the runs (libpq reads PGPASSWORD)
              value: postgresql://$(PGUSER)@pico-postgres:5432/mlflow
            - name: MLFLOW_AUTH_CONFIG_PATH  # written by the entry point (the root filesystem is read-only)
              value: /tmp/mlflow-auth/basic_auth.ini
            - name: HOME
              value: /tmp
          readinessProbe:
            httpGet:
              path: /health
              port: http
            periodSeconds: 10
          livenessProbe:
            httpGet:
              path: /health
              port: http
            initialDelaySeconds: 60
            periodSeconds: 30
          resources:
            requests:
              cpu: 500m
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir: {}
